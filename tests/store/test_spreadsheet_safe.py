"""`hai export --spreadsheet-safe`: a copy whose formula-like text cells are defused; the
research export itself stays exact."""

from __future__ import annotations

import csv
import subprocess
from pathlib import Path

from app.schemas import ParticipantCreate
from app.settings import Settings
from app.store import Store
from app.store.export import make_spreadsheet_safe
from hai_server import HAI, REPO


def _participants(folder: Path) -> dict[str, dict[str, str]]:
    with open(folder / "participants.csv", newline="") as f:
        return {r["participant_id"]: r for r in csv.DictReader(f)}


def test_the_spreadsheet_safe_copy_defuses_formulas_and_the_export_stays_exact(tmp_path: Path) -> None:
    data = tmp_path / "data"
    notes = {"f1": '=HYPERLINK("http://evil.example","click")', "f2": "+1+1", "f3": "-2+3", "f4": "@SUM(A1)", "f5": "plain -5"}
    store = Store(Settings(data=data))
    for pid, note in notes.items():
        store.create_participant(ParticipantCreate(id=pid, note=note, gender="-x"))
    store.close()
    for out, extra in (("exact", []), ("safe", ["--spreadsheet-safe"])):
        r = subprocess.run(
            [*HAI, "export", "--out", str(tmp_path / out), *extra, "--data", str(data)],
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert r.returncode == 0, r.stderr
    exact, safe = _participants(tmp_path / "exact"), _participants(tmp_path / "safe")
    for pid, note in notes.items():
        assert exact[pid]["note"] == note  # the research export: exactly what was entered
        assert safe[pid]["note"] == (note if note[0] not in "=+-@" else "'" + note)
        assert safe[pid]["gender"] == "'-x"
    assert "apostrophe" in (tmp_path / "safe" / "SPREADSHEET_SAFE.txt").read_text()
    assert not (tmp_path / "exact" / "SPREADSHEET_SAFE.txt").exists()


def test_numbers_keep_their_sign_and_tsv_files_are_covered(tmp_path: Path) -> None:
    (tmp_path / "t.csv").write_text("psi,label,n\n-0.005,-0.005x,-3\n1e-3,=1+1,4\n")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "m.tsv").write_text("a\tb\n-1.5\t@x\n")
    assert make_spreadsheet_safe(tmp_path) == 3
    assert (tmp_path / "t.csv").read_text().splitlines()[1:] == ["-0.005,'-0.005x,-3", "1e-3,'=1+1,4"]
    assert (tmp_path / "sub" / "m.tsv").read_text().splitlines()[1] == "-1.5\t'@x"
