"""The trials of an export in BIDS motion layout (BIDS 1.9+, the motion modality).

One run per trial: ``sub-<label>/motion/sub-<label>_task-walk_tracksys-virtualfield_run-<trial>_*``
with ``_motion.tsv`` (no header; one row per 50 ms tick of active time from the trial's
start, ``n/a`` on the rows of missed ticks so that row k is at k / 20 s),
``_channels.tsv`` (names, types, units), ``_motion.json`` (nominal and effective
sampling frequency) and ``_events.tsv`` (task starts, reaches, pauses, ... with onsets on
the same clock). ``participants.tsv`` and per-participant ``_scans.tsv`` (the condition of
each run) come with JSON sidecars describing their columns. docs/DATA.md has the details.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from experiments.data.schema import TICK_SECONDS, split_events

BIDS_VERSION = "1.10.0"
TASK = "walk"
TRACKSYS = "virtualfield"
SAMPLING_FREQUENCY = 1.0 / TICK_SECONDS
NA = "n/a"

#: (channel name, samples.csv column, component, BIDS type, tracked point, units, description)
CHANNELS: tuple[tuple[str, str, str, str, str, str, str], ...] = (
    ("latency", "t", NA, "LATENCY", NA, "s", "active time of the sample since the trial started (n/a on missed ticks)"),
    ("p_x", "px", "x", "POS", "participant", "m", "participant position, world frame"),
    ("p_y", "py", "y", "POS", "participant", "m", "participant position, world frame"),
    ("p_yaw", "p_yaw", "z", "ORNT", "participant", "rad", "participant body yaw about +z, counter-clockwise from +x"),
    (
        "p_face_yaw",
        "p_face_yaw",
        "z",
        "ORNT",
        "participant_face",
        "rad",
        "participant view yaw about +z (the head-mounted display substitute)",
    ),
    ("r_x", "rx", "x", "POS", "robot", "m", "robot position, world frame"),
    ("r_y", "ry", "y", "POS", "robot", "m", "robot position, world frame"),
    ("r_yaw", "r_yaw", "z", "ORNT", "robot", "rad", "robot body yaw about +z, counter-clockwise from +x"),
    ("target_x", "target_x", "x", "POS", "target", "m", "position of the current target (pole or the robot's object)"),
    ("target_y", "target_y", "y", "POS", "target", "m", "position of the current target (pole or the robot's object)"),
    ("r_c", "r_c", NA, "MISC", "robot", NA, "model robot's internal state c (control); n/a for the random walker"),
    ("r_a", "r_a", NA, "MISC", "robot", NA, "model robot's internal state a (acceptance); n/a for the random walker"),
    ("est_c", "est_c", NA, "MISC", "robot", NA, "model robot's estimate of the participant's c"),
    ("est_a", "est_a", NA, "MISC", "robot", NA, "model robot's estimate of the participant's a"),
)
EVENT_COLUMNS = ("onset", "duration", "trial_type", "task", "target", "tick")


def label(participant_id: str) -> str:
    """A BIDS label (letters and digits only) for a participant ID."""
    return re.sub(r"[^A-Za-z0-9]", "", participant_id)


def _labels(ids: list[str]) -> dict[str, str]:
    out: dict[str, str] = {}
    taken: set[str] = set()
    for pid in ids:
        base = label(pid) or "x"
        lab, n = base, 1
        while lab in taken:  # "P-1" and "P_1" both strip to "P1"
            n += 1
            lab = f"{base}{n}"
        taken.add(lab)
        out[pid] = lab
    return out


def _tsv(df: pd.DataFrame, path: Path, *, header: bool = True) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    df.to_csv(path, sep="\t", index=False, header=header, na_rep=NA, lineterminator="\n", encoding="utf-8")


def _json(obj: Any, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(obj, indent=2, ensure_ascii=False) + "\n", encoding="utf-8")


def run_stem(sub: str, trial: int) -> str:
    return f"sub-{sub}_task-{TASK}_tracksys-{TRACKSYS}_run-{int(trial)}"


def motion_frame(trial_samples: pd.DataFrame) -> tuple[pd.DataFrame, int]:
    """The run's motion.tsv (channels in CHANNELS order) on the full tick grid, and how many
    of its rows are real samples (the others are missed ticks, all n/a)."""
    s = trial_samples.sort_values("tick")
    ticks = s["tick"].to_numpy(np.int64)
    t0 = int(ticks[0])
    n = int(ticks[-1]) - t0 + 1
    grid = pd.DataFrame(index=np.arange(n))
    idx = ticks - t0
    for name, col, *_ in CHANNELS:
        values = np.full(n, np.nan)
        values[idx] = s[col].to_numpy(float)
        grid[name] = values
    return grid, len(s)


def events_frame(trial_samples: pd.DataFrame) -> pd.DataFrame:
    """One row per event of the trial; onsets on the motion.tsv clock (tick - first tick) / 20."""
    s = trial_samples.sort_values("tick")
    t0 = int(s["tick"].iloc[0])
    rows = []
    for tick, task, target, ev in s[["tick", "task", "target", "event"]].itertuples(index=False, name=None):
        for e in split_events(str(ev)):
            rows.append(
                {
                    "onset": round((int(tick) - t0) * TICK_SECONDS, 6),
                    "duration": 0.0,
                    "trial_type": e,
                    "task": int(task),
                    "target": target,
                    "tick": int(tick),
                }
            )
    return pd.DataFrame(rows, columns=list(EVENT_COLUMNS))


def channels_frame() -> pd.DataFrame:
    return pd.DataFrame(
        [
            {"name": n, "component": comp, "type": typ, "tracked_point": tp, "units": u, "description": d}
            for n, _, comp, typ, tp, u, d in CHANNELS
        ]
    )


def write_bids(root: Path, *, samples: pd.DataFrame, trials: pd.DataFrame, participants: pd.DataFrame, meta: Mapping[str, Any]) -> None:
    """Write the BIDS files of the export's trials into ``root`` (which exists)."""
    trial_rows = samples[samples["phase"] == "trial"]
    # Only participants with trial samples get a sub- folder, and BIDS wants the two to match.
    subs = _labels(sorted(set(trial_rows["participant_id"])))
    cond = trials.set_index(["participant_id", "trial"])
    _json(
        {
            "Name": "Spatial human-robot interaction in a virtual field (trials)",
            "BIDSVersion": BIDS_VERSION,
            "DatasetType": "raw",
            "GeneratedBy": [
                {"Name": "hai", "Version": str(meta.get("software_version", "unknown")), "Description": "hai export --format bids-motion"}
            ],
            "SourceDatasets": [{"URL": "file:sourcedata/hai/", "Version": str(meta.get("config_hash", ""))[:16]}],
        },
        root / "dataset_description.json",
    )
    (root / "README").write_text(
        "Trials of a spatial human-robot interaction study run on the hai platform: a participant walks to targets\n"
        "in a 16 m x 12 m virtual field past a robot, logged at 20 Hz. One run per trial; the condition of each run\n"
        "is in sub-*/sub-*_scans.tsv. sourcedata/hai/ holds the complete tabular export (samples, tasks, trials,\n"
        "questionnaire, participants, codebook.csv, meta.json with the configuration).\n",
        encoding="utf-8",
    )
    p = participants[participants["participant_id"].isin(subs)]
    missing = sorted(set(subs) - set(p["participant_id"]))
    if missing:
        p = pd.concat([p, pd.DataFrame({"participant_id": missing, "age": np.nan, "gender": ""})], ignore_index=True)
    p = p.assign(participant_id_bids=[f"sub-{subs[x]}" for x in p["participant_id"]])
    ptsv = pd.DataFrame(
        {
            "participant_id": p["participant_id_bids"],
            "hai_id": p["participant_id"],
            "age": p["age"],
            "gender": p["gender"].replace("", np.nan),
        }
    )
    _tsv(ptsv, root / "participants.tsv")
    _json(
        {
            "participant_id": {"Description": "BIDS label: the hai participant ID with anything but letters and digits removed"},
            "hai_id": {"Description": "participant_id in the hai export (sourcedata/hai/participants.csv)"},
            "age": {"Description": "age as entered by the experimenter", "Units": "year"},
            "gender": {"Description": "gender as entered by the experimenter (free text)"},
        },
        root / "participants.json",
    )
    _json(
        {
            "TaskName": TASK,
            "TaskDescription": "walk to the target shown in red (a pole, or the object the robot holds) while a robot moves in the field",
        },
        root / f"task-{TASK}_motion.json",
    )
    _json(
        {
            "trial_type": {"Description": "event logged at this sample", "Levels": {
                "task_start": "a task's first sample", "reached": "the participant reached the target",
                "paused": "last sample before a pause (disconnection or server down)", "resumed": "first sample after a pause",
                "focus_lost": "the participant's page lost keyboard focus", "focus_gained": "it got focus back",
                "skipped": "the experimenter skipped the task",
                "late_input": "an input change reached the server after the sample before was logged: this sample puts it where it happened, so its step is not one tick's walking",
                "bumped": "the participant walked into a wall, a pole or the robot (the page's neutral cue)"}},
            "task": {"Description": "task number within the trial (1..10)"},
            "target": {"Description": "pole:K (pole index K) or object (the object the robot holds)"},
            "tick": {"Description": "tick of the event in samples.csv (50 ms periods of active time)"},
        },
        root / f"task-{TASK}_events.json",
    )  # fmt: skip
    _json(
        {
            "condition": {"Description": "robot condition of the run: psi=<value> (model robot) or RW (random walker)"},
            "psi": {"Description": "consideration psi of the model robot; n/a for RW"},
            "status": {"Description": "trial status at export: done, aborted or running"},
        },
        root / "scans.json",
    )
    channels = channels_frame()
    counts = channels["type"].value_counts()
    for (pid, trial), g in trial_rows.groupby(["participant_id", "trial"], sort=True):
        sub = subs[pid]
        stem = run_stem(sub, int(trial))
        folder = root / f"sub-{sub}" / "motion"
        motion, n_real = motion_frame(g)
        _tsv(motion, folder / f"{stem}_motion.tsv", header=False)
        _tsv(channels, folder / f"{stem}_channels.tsv")
        duration = len(motion) * TICK_SECONDS
        _json(
            {
                "TaskName": TASK,
                "SamplingFrequency": SAMPLING_FREQUENCY,
                "SamplingFrequencyEffective": n_real / duration,
                "RecordingDuration": duration,
                "MissingValues": NA,
                "TrackingSystemName": "hai virtual field: positions computed by the server at 20 Hz",
                "SoftwareVersions": str(meta.get("software_version", "unknown")),
                "MotionChannelCount": int(len(channels)),
                "POSChannelCount": int(counts.get("POS", 0)),
                "ORNTChannelCount": int(counts.get("ORNT", 0)),
                "LATENCYChannelCount": int(counts.get("LATENCY", 0)),
                "MiscChannelCount": int(counts.get("MISC", 0)),
                "TrackedPointsCount": int(channels.loc[channels["tracked_point"] != NA, "tracked_point"].nunique()),
            },
            folder / f"{stem}_motion.json",
        )
        _tsv(events_frame(g), folder / f"{stem.replace(f'_tracksys-{TRACKSYS}', '')}_events.tsv")
    for pid, sub in subs.items():
        mine = trial_rows[trial_rows["participant_id"] == pid]
        runs = sorted(mine["trial"].unique())
        _tsv(
            pd.DataFrame(
                {
                    "filename": [f"motion/{run_stem(sub, int(t))}_motion.tsv" for t in runs],
                    "condition": [cond.loc[(pid, t), "condition"] if (pid, t) in cond.index else NA for t in runs],
                    "psi": [cond.loc[(pid, t), "psi"] if (pid, t) in cond.index else np.nan for t in runs],
                    "status": [cond.loc[(pid, t), "status"] if (pid, t) in cond.index else NA for t in runs],
                }
            ),
            root / f"sub-{sub}" / f"sub-{sub}_scans.tsv",
        )
