"""The data format, the simulations, the analysis and the fits of the platform; imports only ``model``.

``data`` (the export format, docs/DATA.md) is the bottom; ``analysis`` reads it (``hai analyze``);
``simulation`` writes it headless and analyses it over seeds (``hai simulate``); ``fitting`` fits the
participant model to it (``hai fit``, docs/FIT.md). Each imports only those before it.
"""
