"""--format parquet (read back by the one reader) and --format bids-motion (checked with the
official BIDS validator and the BIDS schema's file-name rules)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from experiments.data.bids import CHANNELS, TASK, TRACKSYS, run_stem
from experiments.data.export import BIDS_SOURCE_DIR, read_export, write_export
from experiments.data.schema import ExportError


def test_parquet_samples_read_back_exactly(frames: dict, small_export: Path, tmp_path: Path) -> None:
    out = write_export(tmp_path / "pq", format="parquet", **frames)
    assert (out / "samples.parquet").is_file() and not (out / "samples.csv").exists()
    a, b = read_export(out), read_export(small_export)
    pd.testing.assert_frame_equal(a.samples, b.samples)
    pd.testing.assert_frame_equal(a.tasks, b.tasks)
    assert (out / "samples.parquet").stat().st_size < (small_export / "samples.csv").stat().st_size


def test_parquet_problems_are_named(frames: dict, tmp_path: Path) -> None:
    out = write_export(tmp_path / "pq", format="parquet", **frames)
    shutil.copy(tmp_path / "pq" / "tasks.csv", out / "samples.csv")
    with pytest.raises(ExportError, match="both samples.csv and samples.parquet"):
        read_export(out)
    (out / "samples.csv").unlink()
    bad = frames["samples"].copy()
    bad.loc[3, "px"] = np.nan
    bad.to_parquet(out / "samples.parquet", index=False)
    with pytest.raises(ExportError, match=r"samples.parquet, column 'px', row 4 \(line 5\): empty value in a required column"):
        read_export(out)
    (out / "samples.parquet").write_bytes(b"not parquet")
    with pytest.raises(ExportError, match="not a readable Parquet file"):
        read_export(out)


def test_unknown_format_is_refused(frames: dict, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="format must be one of csv, parquet, bids-motion"):
        write_export(tmp_path / "x", format="xlsx", **frames)
    assert not (tmp_path / "x").exists()


@pytest.fixture
def bids_export(frames: dict, tmp_path: Path) -> Path:
    # Drop two ticks of P001's trial 1 as if the loop had missed them.
    s = frames["samples"]
    gone = s.index[(s["participant_id"] == "P001") & (s["trial"] == 1) & s["tick"].isin([40, 41])]
    frames["samples"] = s.drop(index=gone).reset_index(drop=True)
    return write_export(tmp_path / "bids", format="bids-motion", **frames)


def test_bids_motion_layout_per_trial(bids_export: Path, frames: dict) -> None:
    folder = bids_export / "sub-P001" / "motion"
    stem = run_stem("P001", 1)
    assert stem == f"sub-P001_task-{TASK}_tracksys-{TRACKSYS}_run-1"
    for suffix in ("_motion.tsv", "_channels.tsv", "_motion.json"):
        assert (folder / f"{stem}{suffix}").is_file()
    assert (folder / f"sub-P001_task-{TASK}_run-1_events.tsv").is_file()
    # 12 trials of 4 participants x 3 trials.
    assert len(list(bids_export.glob("sub-*/motion/*_motion.tsv"))) == 12
    channels = pd.read_csv(folder / f"{stem}_channels.tsv", sep="\t", keep_default_na=False)
    assert list(channels.columns[:5]) == ["name", "component", "type", "tracked_point", "units"]
    assert dict(zip(channels["name"], channels["units"]))["p_x"] == "m" and dict(zip(channels["name"], channels["units"]))["r_yaw"] == "rad"
    motion = pd.read_csv(folder / f"{stem}_motion.tsv", sep="\t", header=None, na_values="n/a")
    assert motion.shape[1] == len(CHANNELS) == len(channels)
    trial = frames["samples"][(frames["samples"]["participant_id"] == "P001") & (frames["samples"]["trial"] == 1)]
    n_ticks = int(trial["tick"].max() - trial["tick"].min() + 1)
    assert len(motion) == n_ticks  # the full tick grid ...
    assert motion.iloc[40:42].isna().all().all() and motion.iloc[39].notna()[1]  # ... n/a on the missed ticks
    side = json.loads((folder / f"{stem}_motion.json").read_text())
    assert side["SamplingFrequency"] == 20.0
    assert side["SamplingFrequencyEffective"] == pytest.approx(20.0 * (n_ticks - 2) / n_ticks)
    assert side["RecordingDuration"] == pytest.approx(n_ticks * 0.05)
    px = np.asarray(trial.sort_values("tick")["px"])
    assert motion[1].dropna().to_numpy() == pytest.approx(px)
    events = pd.read_csv(folder / f"sub-P001_task-{TASK}_run-1_events.tsv", sep="\t")
    assert list(events.columns[:3]) == ["onset", "duration", "trial_type"]
    starts = events[events["trial_type"] == "task_start"]
    assert list(starts["task"]) == list(range(1, 11))
    assert events["onset"].to_numpy() == pytest.approx(events["tick"].to_numpy() * 0.05)  # trials start at tick 0
    assert {"reached", "paused", "resumed"} <= set(events["trial_type"])  # trial 1 of P001 has the pause
    scans = pd.read_csv(bids_export / "sub-P001" / "sub-P001_scans.tsv", sep="\t")
    assert list(scans["condition"]) == list(frames["trials"].query("participant_id == 'P001'").sort_values("trial")["condition"])


def test_a_bids_export_reads_back_through_its_sourcedata(bids_export: Path) -> None:
    e = read_export(bids_export)
    assert e.path == bids_export / BIDS_SOURCE_DIR and len(e.trials) == 12


def _bids_validator() -> list[str]:
    exe = Path(sys.executable).with_name("bids-validator-deno")
    return [str(exe)]


def test_bids_export_passes_the_bids_validator(bids_export: Path) -> None:
    proc = subprocess.run([*_bids_validator(), str(bids_export), "--format", "json"], capture_output=True, text=True, timeout=300)
    report = json.loads(proc.stdout)
    errors = [i for i in report["issues"]["issues"] if i["severity"] == "error"]
    assert errors == [], errors[:5]
    assert proc.returncode == 0
    assert report["summary"]["modalities"] == ["motion"] and report["summary"]["tasks"] == [TASK]
    assert len(report["summary"]["subjects"]) == 4


def test_the_bids_validator_would_catch_a_broken_export(bids_export: Path) -> None:
    # The check above is only worth something if the validator reads our files: break one.
    side = next(bids_export.glob("sub-P001/motion/*run-1_motion.json"))
    d = json.loads(side.read_text())
    del d["SamplingFrequency"]
    side.write_text(json.dumps(d))
    ch = next(bids_export.glob("sub-P002/motion/*run-1_channels.tsv"))
    ch.write_text(ch.read_text().replace("\tPOS\t", "\tPOSITION\t", 1))
    proc = subprocess.run([*_bids_validator(), str(bids_export), "--format", "json"], capture_output=True, text=True, timeout=300)
    codes = {i["code"] for i in json.loads(proc.stdout)["issues"]["issues"] if i["severity"] == "error"}
    assert {"SIDECAR_KEY_REQUIRED", "TSV_VALUE_INCORRECT_TYPE"} <= codes and proc.returncode != 0


def test_every_bids_file_name_matches_the_bids_schema(bids_export: Path) -> None:
    from bidsschematools.validator import validate_bids

    result = validate_bids(str(bids_export), report_path=False)
    assert result["path_tracking"] == []  # no file the schema's name rules do not match
    listed = {Path(p).relative_to(bids_export).as_posix() for p in result["path_listing"]}
    assert "sub-P001/motion/sub-P001_task-walk_tracksys-virtualfield_run-1_motion.tsv" in listed


def test_bids_labels_are_alphanumeric_and_never_collide() -> None:
    from experiments.data.bids import _labels

    assert _labels(["P-1", "P_1", "P1", "__", "sim-003"]) == {"P-1": "P1", "P_1": "P12", "P1": "P13", "__": "x", "sim-003": "sim003"}
