"""The key-press walk stays short: the files one key press passes through, traced (tests/support/walk.py)."""

from __future__ import annotations

import re
from pathlib import Path

from walk import REPO, trace

#: The bound docs/ARCHITECTURE.md states ("A key press, from the browser to the log").
MAX_FILES, MAX_RETURNS = 13, 4


def test_the_key_press_walk_enters_few_files_and_returns_to_few(tmp_path: Path) -> None:
    walk = trace(tmp_path / "data")
    # The milestones, so that a tracer that saw nothing cannot pass.
    for f in ("app/live/keysocket.py", "app/flow/participant.py", "app/flow/avatar.py", "model/", "app/store/writer.py"):
        assert f in walk.files, f"{f} is not on the walk:\n{walk.report()}"
    assert "model/trial.py" in walk.model_files and "model/field.py" in walk.model_files
    assert len(walk.files) <= MAX_FILES and walk.returns <= MAX_RETURNS, walk.report()
    doc = (REPO / "docs" / "ARCHITECTURE.md").read_text()
    stated = re.search(r"enters\s+(\d+)\s+files\s+with\s+(\d+)\s+returns", doc)
    assert stated is not None and (int(stated[1]), int(stated[2])) == (MAX_FILES, MAX_RETURNS), "docs/ARCHITECTURE.md states another bound"
