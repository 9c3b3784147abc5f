"""`hai backup` during a running trial, restored as docs/DEPLOYMENT.md says (the SQLite file
copied into a data folder; pg_restore into an empty database): the restored database
exports what the original exports, up to the backup's moment, and nothing else."""

from __future__ import annotations

import shutil
import subprocess
import time
from pathlib import Path

import pandas as pd
import pytest

from app.store.backup import pg_tool
from experiments.data.export import read_export
from hai_server import ServerProcess
from hai_wsclient import KeyClient

pytestmark = pytest.mark.slow
KEY = ["participant_id", "phase", "trial", "tick"]


def _rows(srv: ServerProcess, pid: str) -> int:
    return int(srv.query("SELECT count(*) FROM samples WHERE participant_id = ?", (pid,))[0][0])


def _wait_rows(srv: ServerProcess, pid: str, n: int) -> None:
    deadline = time.monotonic() + 30
    while _rows(srv, pid) < n:
        assert time.monotonic() < deadline, f"fewer than {n} rows of {pid}"
        time.sleep(0.1)


def _restore(srv: ServerProcess, backup: Path, tmp_path: Path, request: pytest.FixtureRequest) -> list[str]:
    """The restore of docs/DEPLOYMENT.md; returns the options that point `hai export` at it."""
    if srv.database_url is None:
        folder = tmp_path / "restored"
        folder.mkdir()
        shutil.copy2(backup, folder / "hai.sqlite3")
        return ["--data", str(folder)]
    url = request.getfixturevalue("pg_cluster").new_database("restored")
    r = subprocess.run([pg_tool("pg_restore"), "--no-owner", "--exit-on-error", "--dbname", url.replace("postgresql+psycopg://", "postgresql://"),
                        str(backup)], capture_output=True, text=True, timeout=300)  # fmt: skip
    assert r.returncode == 0, r.stderr
    return ["--database-url", url]


def test_a_backup_during_a_trial_restores_to_the_export_up_to_its_moment(
    database: str | None, start_server, tmp_path: Path, request: pytest.FixtureRequest
) -> None:
    srv: ServerProcess = start_server()  # on SQLite and on PostgreSQL (the `database` fixture)
    p = srv.add_participant("backup-1", "--no-familiarization", "--no-practice", "--conditions", "psi=0.5")
    srv.add_participant("backup-2", "--note", "not started")
    backup = tmp_path / "hai.backup"
    with KeyClient(srv.ws_url, p.path) as c:
        c.wait_for(type="screen", screen="instructions")
        c.start()
        c.wait_for(type="screen", screen="running")
        c.keys("WA")
        _wait_rows(srv, p.id, 40)
        t0 = time.time()
        srv.cli("backup", "--out", str(backup))  # while the writer commits every 0.25 s
        t1 = time.time()
        _wait_rows(srv, p.id, _rows(srv, p.id) + 40)  # the trial goes on after the backup
    again = srv.cli("backup", "--out", str(backup), check=False)
    assert again.returncode == 2 and "exists" in again.stderr  # a backup never replaces one
    original, restored = tmp_path / "original", tmp_path / "from-backup"
    srv.cli("export", "--out", str(original))
    srv.cli("export", "--out", str(restored), *_restore(srv, backup, tmp_path, request))

    o, r = read_export(original, require_trials=False), read_export(restored, require_trials=False)
    assert len(r.samples) >= 40 and len(o.samples) >= len(r.samples) + 40
    # Every restored row is the original's row, and they are the original's first rows: up to
    # the backup's last tick, the two exports hold the same samples.
    last = int(r.samples["tick"].max())
    prefix = o.samples[o.samples["tick"] <= last].reset_index(drop=True)
    pd.testing.assert_frame_equal(r.samples.reset_index(drop=True), prefix, check_dtype=False)
    # The backup's moment lies between its start and its end: what was committed before it
    # began (the writer commits within 0.25 s) is in it, nothing logged after it ended is.
    assert (o.samples.loc[o.samples["wall_time"] < t0 - 1.0, "tick"] <= last).all()
    assert (r.samples["wall_time"] <= t1).all()
    pd.testing.assert_frame_equal(r.participants, o.participants)
    pd.testing.assert_frame_equal(r.questionnaire, o.questionnaire)
    static = ["participant_id", "trial", "condition", "psi", "robot_c0", "robot_a0", "seed", "status", "started_at"]
    pd.testing.assert_frame_equal(r.trials[static], o.trials[static])
    assert r.meta.config == o.meta.config


def test_backup_refuses_what_it_cannot_do(tmp_path: Path, server: ServerProcess) -> None:
    missing = server.cli("backup", "--out", str(tmp_path / "x.backup"), "--data", str(tmp_path / "nothing-here"), check=False)
    assert missing.returncode == 2 and "no database at" in missing.stderr
    nowhere = server.cli("backup", "--out", str(tmp_path / "no" / "such" / "x.backup"), check=False)
    assert nowhere.returncode == 2 and "is not a folder" in nowhere.stderr
