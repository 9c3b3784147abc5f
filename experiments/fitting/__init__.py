"""``hai fit`` (docs/FIT.md): a participant's psi and c0 fitted to a logged trial (``fit``, with what
the participant saw, ``fit_view``, its clearance rule, ``fit_clearance``, and its perception error,
``fit_perception``), pooled per participant (``fit_pool``), checked on simulated experiments
(``fit_recovery``, ``fit_diagnose``) and drawn (``fit_figures``)."""
