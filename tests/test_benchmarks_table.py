"""docs/benchmarks/README.md is the table docs/benchmarks/table.py makes from the JSON files there."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from doc_script import load

ROOT = Path(__file__).resolve().parents[1]
FOLDER = ROOT / "docs" / "benchmarks"


def _table():
    return load(FOLDER / "table.py", "bench_table")


def test_the_table_is_up_to_date_with_the_json_files() -> None:
    assert (FOLDER / "README.md").read_text() == _table().render(FOLDER), (
        "docs/benchmarks/README.md is stale: run .venv/bin/python docs/benchmarks/table.py"
    )


def test_every_json_file_there_has_a_row() -> None:
    text = (FOLDER / "README.md").read_text()
    for path in FOLDER.glob("*.json"):
        assert f"[{path.name}]({path.name})" in text


def test_a_recorded_run_and_a_bare_bench_line_each_get_a_row_with_their_command_and_load(tmp_path: Path) -> None:
    (tmp_path / "model.json").write_text(
        json.dumps(
            {
                "bench": "model",
                "command": "hai bench model --json",
                "started": "2026-01-01T00:00:00+00:00",
                "commit": "abc1234",
                "load_average": [1.5, 2.25],
                "result": {"tick_us_p50": 48.0, "tick_us_p99": 110.5, "grid": "41x41"},
            }
        )
    )
    (tmp_path / "load-50.json").write_text(json.dumps({"lost_rows": 0, "tick_late_ms_p99": 4.6, "load_avg_1m": 1.3}))
    (tmp_path / "newbench.json").write_text(json.dumps({"speed": 3, "label": "x"}))
    text = _table().render(tmp_path)
    model = next(line for line in text.splitlines() if "model.json" in line)
    assert "`hai bench model --json`" in model and "1.5 → 2.25" in model and "abc1234" in model
    assert "tick_us_p99 110.5" in model and "41x41" not in model
    load = next(line for line in text.splitlines() if "load-50.json" in line)
    assert "lost_rows 0" in load and "tick_late_ms_p99 4.6" in load and "| 1.3 |" in load and "not recorded" in load
    assert "speed 3" in next(line for line in text.splitlines() if "newbench.json" in line)


def test_a_file_that_is_not_a_json_object_is_named(tmp_path: Path) -> None:
    (tmp_path / "server.json").write_text("{not json")
    with pytest.raises(SystemExit, match="server.json is not a JSON file"):
        _table().render(tmp_path)
    (tmp_path / "server.json").write_text("[1, 2]")
    with pytest.raises(SystemExit, match="server.json holds a JSON list"):
        _table().render(tmp_path)


def test_a_run_of_several_steps_shows_its_per_step_figures_in_step_order(tmp_path: Path) -> None:
    steps = [{"step": n, "tick_late_ms_p99": p99, "machine_steal_pct": steal} for n, p99, steal in ((25, 2.5, 0.1), (100, 6.2, 3.0))]
    (tmp_path / "load-steps.json").write_text(
        json.dumps(
            {
                "bench": "load",
                "command": "hai bench load --participants 25,100 --json",
                "lines": [*steps, {"ceiling": True}],
                "result": {"ceiling": True, "participants_within_budget": 25, "breaks_at": 100},
            }
        )
    )
    row = next(line for line in _table().render(tmp_path).splitlines() if "load-steps.json" in line)
    assert "by step: tick_late_ms_p99 [2.5, 6.2], machine_steal_pct [0.1, 3]" in row
    # A figure some step lacks (an older run) is left out rather than shown half.
    assert "late_over_budget_pct_without_steal" not in row
