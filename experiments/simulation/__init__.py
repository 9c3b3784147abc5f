"""Simulated experiments and the model's checks (docs/MODEL.md, docs/reproduction/): the paper's
design (``design``) run headless into an export (``simulate``), over seeds (``sweep``, ``power``,
``sbc``, on Dask with ``cluster``), the paper's figures (``sim_figures``), the re-simulation of a
logged trial (``resimulate``), and the checks of the simulated participant and robot (``control``,
``calibrate``, ``perception``, ``perception_sources``, ``recovery``, ``stability``)."""
