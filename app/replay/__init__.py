"""Replay of a logged trial: its trace from the log (`trace.py`), the page that plays it
(`page.py`) and its viser recordings (`recording.py`), one per view."""

from typing import Literal

# Here, not in recording.py: the server checks a view's name without importing viser,
# which only the worker that builds a recording needs (app/web/heavy.py).
View = Literal["first-person", "top-down"]
VIEWS: tuple[View, ...] = ("first-person", "top-down")
