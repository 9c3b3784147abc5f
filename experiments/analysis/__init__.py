"""The analysis of an export behind ``hai analyze`` (docs/DATA.md, Statistics): ``analyze`` runs it,
``primary`` computes the primary outcomes once (also for the sweep and the power analysis), with
``stats``, ``bayes``, ``repeated`` and ``secondary``; ``figures``, ``report`` (with ``fit_report``'s
section) and ``checks`` (warnings, provenance) present it; ``extras`` names the install extra it needs."""
