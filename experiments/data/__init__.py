"""The export format (docs/DATA.md), one home for the server, the simulation and the analysis: its
columns and conditions (``schema``), the one writer and reader (``export``, ``validation``), the
samples row (``records``), tasks.csv and the measures it carries (``tasks``, ``measures``,
``navigation``), the questionnaire instruments (``instruments``), and the self-description and
BIDS copy of an export folder (``codebook``, ``bids``)."""
