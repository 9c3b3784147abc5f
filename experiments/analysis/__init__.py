"""The analysis of an export behind ``hai analyze`` (docs/DATA.md, Statistics): ``analyze`` runs it,
from ``stats``, ``bayes``, ``repeated`` and ``secondary`` to ``figures``, ``report`` (with
``fit_report``'s section) and ``checks`` (warnings, provenance); ``extras`` names the install extra it needs."""
