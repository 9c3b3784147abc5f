"""The experiment server (FastAPI + viser) and the `hai` command line."""
