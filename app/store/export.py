"""The export (docs/DATA.md) from the database: one read snapshot, written by experiments/'s writer."""

from __future__ import annotations

import io
import json
import shutil
import tempfile
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from sqlalchemy import Connection, select

from app.store.studies import external_ids_of
from app.store.tables import STORED_SAMPLE_COLUMNS, participants, phases, questionnaire_answers, samples, telemetry, withdrawals
from experiments.data.export import write_export
from experiments.data.schema import (
    PHASES,
    QUESTIONNAIRE_COLUMNS,
    TRIAL_COLUMNS,
    TRIAL_EXTRA_COLUMNS,
    event_pattern,
    iso_time,
)
from model.condition import Condition

_PHASE_RANK = {p: i for i, p in enumerate(PHASES)}


def frames(conn: Connection, *, pseudonymise: bool = False, text_items: frozenset[str] = frozenset()) -> dict[str, pd.DataFrame]:
    """The export's tables as DataFrames with the core columns (docs/DATA.md); call within one read transaction.

    `pseudonymise`: a shareable export without the recruitment platforms' IDs and without
    free text (the note, gender as typed, and the answers to the `text_items`).
    """
    s = _frame(conn, select(*[samples.c[c] for c in STORED_SAMPLE_COLUMNS]))
    ph = _frame(conn, phases.select().where(phases.c.phase == "trial"))
    parts = _frame(conn, participants.select().order_by(participants.c.created_at, participants.c.id))
    a = questionnaire_answers
    q = _frame(conn, select(*[a.c[c] for c in QUESTIONNAIRE_COLUMNS]).order_by(a.c.participant_id, a.c.trial, a.c.item))
    s["_rank"] = s["phase"].map(_PHASE_RANK)
    s = s.sort_values(["participant_id", "_rank", "trial", "tick"], kind="stable").drop(columns="_rank")
    s = s.reset_index(drop=True)
    for c in ("condition", "keys", "event"):
        s[c] = s[c].fillna("").astype(str)
    ext = external_ids_of(conn, None)
    gone = _frame(conn, withdrawals.select().order_by(withdrawals.c.withdrawn_at))
    preflight = [json.loads(x).get("fps") if isinstance(x, str) and x else np.nan for x in parts["preflight_result"]]
    participants_df = pd.DataFrame(
        {
            "participant_id": parts["id"].astype(str),
            "external_id": parts["external_id"].fillna("").astype(str),
            "age": parts["age"].astype(float),
            "gender": parts["gender"].fillna("").astype(str),
            "note": parts["note"].fillna("").astype(str),
            "created_at": [iso_time(t, "seconds") for t in parts["created_at"]],
            "study": parts["study_id"].astype(str),
            "lifecycle": parts["lifecycle"].astype(str),
            "pilot": parts["pilot"].astype(bool).astype(np.int64),
            "language": parts["lang"].astype(str),
            "rotation_row": parts["rotation_index"].astype("Int64"),  # a whole number; empty when set by hand
            "external_ids": [_platform_json(ext[p]) if p in ext else "" for p in parts["id"]],
            "preflight_fps": np.asarray(preflight, dtype=float),
        },
    )
    if len(gone):  # the withdrawal itself, without any of their data
        w = pd.DataFrame({"participant_id": gone["participant_id"].astype(str), "study": gone["study_id"].astype(str),
                          "lifecycle": "withdrawn", "pilot": 0})  # fmt: skip
        participants_df = pd.concat([participants_df, w], ignore_index=True)
        for c in ("external_id", "gender", "note", "created_at", "language", "external_ids"):
            participants_df[c] = participants_df[c].fillna("")
        participants_df["pilot"] = participants_df["pilot"].astype(np.int64)
    q = q[list(QUESTIONNAIRE_COLUMNS)]
    if pseudonymise:
        for c in ("external_id", "external_ids", "gender", "note"):
            participants_df[c] = ""
        q = q[~q["item"].isin(text_items)].reset_index(drop=True)
    return {"samples": s, "trials": _trials(ph, s, _frame(conn, telemetry.select())), "participants": participants_df, "questionnaire": q}


def _platform_json(ids: dict[str, list[str]]) -> str:
    """{"PROLIFIC_PID": "…", "SESSION_ID": ["first", "on return"], …}: a key seen with several
    values (a returning participant's new SESSION_ID) has them all, in the order they came."""
    return json.dumps({k: v[0] if len(v) == 1 else v for k, v in ids.items()}, sort_keys=True)


def free_text_items(file_questionnaire: Any) -> frozenset[str]:
    """Item ids whose answers are free text: in the server's questionnaire file and every bundled instrument."""
    from experiments.data.instruments import bundled

    ids = {i.id for i in file_questionnaire.items if i.kind == "text"}
    ids |= {i.id for ins in bundled().values() for i in ins.items() if i.kind == "text"}
    return frozenset(ids)


def trial_frames(conn: Connection, participant_id: str, trial: int) -> dict[str, pd.DataFrame]:
    """One participant's trial: its samples rows (tick order) and its trials.csv row (the replay page)."""
    q = select(*[samples.c[c] for c in STORED_SAMPLE_COLUMNS]).where(
        samples.c.participant_id == participant_id, samples.c.phase == "trial", samples.c.trial == trial
    )
    s = _frame(conn, q.order_by(samples.c.tick))
    for c in ("condition", "keys", "event"):
        s[c] = s[c].fillna("").astype(str)
    ph = _frame(conn, phases.select().where(phases.c.participant_id == participant_id, phases.c.phase == "trial", phases.c.trial == trial))
    tel = _frame(conn, telemetry.select().where(telemetry.c.participant_id == participant_id))
    return {"samples": s, "trials": _trials(ph, s, tel)}


def write(
    f: dict[str, pd.DataFrame],
    meta: dict[str, Any],
    out_dir: str | Path,
    *,
    overwrite: bool = False,
    format: str = "csv",
    spreadsheet_safe: bool = False,
) -> Path:
    out = write_export(
        out_dir, samples=f["samples"], trials=f["trials"], participants=f["participants"], questionnaire=f["questionnaire"],
        meta=meta, overwrite=overwrite, format=format,
    )  # fmt: skip
    if spreadsheet_safe:
        make_spreadsheet_safe(out)
    return out


#: What makes a spreadsheet read a cell as a formula (OWASP's list: = + - @, tab, CR).
_FORMULA_START = r"^[=+\-@\t\r]"
SPREADSHEET_NOTE = """This copy of the export is for opening in a spreadsheet program.
Every text cell that began with = + - @ (or a tab or carriage return) starts with an
apostrophe ' here, so that the program shows it as text instead of running it as a
formula. Numbers are unchanged. For analysis use the plain export (hai export without
--spreadsheet-safe): it holds exactly what was entered. See docs/DATA.md.
"""


def make_spreadsheet_safe(folder: Path) -> int:
    """Prefix the formula-like text cells of every CSV/TSV file in `folder`; the number changed."""
    changed = 0
    for path in sorted([*folder.glob("*.csv"), *folder.rglob("*.tsv")]):
        sep = "\t" if path.suffix == ".tsv" else ","
        df = pd.read_csv(path, dtype=str, keep_default_na=False, sep=sep)
        n = 0
        for c in df.columns:
            col = df[c]
            risky = col.str.contains(_FORMULA_START, regex=True) & pd.to_numeric(col, errors="coerce").isna()
            if risky.any():
                df.loc[risky, c] = "'" + col[risky]
                n += int(risky.sum())
        if n:
            df.to_csv(path, index=False, sep=sep)
            changed += n
    (folder / "SPREADSHEET_SAFE.txt").write_text(SPREADSHEET_NOTE, encoding="utf-8")
    return changed


def zip_bytes(f: dict[str, pd.DataFrame], meta: dict[str, Any], *, spreadsheet_safe: bool = False) -> bytes:
    """The export folder as a zip (for the experimenter page's download)."""
    tmp = Path(tempfile.mkdtemp(prefix="hai-export-"))
    try:
        out = write(f, meta, tmp / "export", spreadsheet_safe=spreadsheet_safe)
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
            for p in sorted(out.iterdir()):
                zf.write(p, arcname=f"hai-export/{p.name}")
        return buf.getvalue()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _frame(conn: Connection, query: Any) -> pd.DataFrame:
    # Not pd.read_sql: its SQLAlchemy adapter lags behind SQLAlchemy releases.
    res = conn.execute(query)
    return pd.DataFrame.from_records(res.fetchall(), columns=list(res.keys()))


def _count_events(events: pd.Series, *names: str) -> int:
    return int(events.str.contains(event_pattern(*names), regex=True).sum()) if len(events) else 0


def _trials(ph: pd.DataFrame, s: pd.DataFrame, tel: pd.DataFrame) -> pd.DataFrame:
    """trials.csv: stored trial state plus counts derived from the committed samples, and
    the page's telemetry where it reported some."""
    rows = []
    reported = {(r.participant_id, int(r.trial)): json.loads(r.measures) for r in tel.itertuples(index=False) if r.phase == "trial"}
    trial_samples = s[s["phase"] == "trial"]
    groups = dict(tuple(trial_samples.groupby(["participant_id", "trial"], sort=False)))
    for r in ph.sort_values(["participant_id", "trial"]).itertuples(index=False):
        g = groups.get((r.participant_id, r.trial))
        if r.status == "pending" and g is None:
            continue  # never started: not a trial yet
        cond = Condition.model_validate_json(r.condition)
        ev = g["event"] if g is not None else pd.Series([], dtype=str)
        ticks = g["tick"].to_numpy(np.int64) if g is not None else np.empty(0, np.int64)
        missed = int(np.clip(np.diff(ticks) - 1, 0, None).sum()) if ticks.size > 1 else 0
        status = {"pending": "running"}.get(r.status, r.status)
        rows.append(
            {
                "participant_id": r.participant_id,
                "trial": int(r.trial),
                "condition": cond.label,
                "psi": np.nan if cond.psi is None else cond.psi,
                "robot_c0": np.nan if cond.initial is None else cond.initial[0],
                "robot_a0": np.nan if cond.initial is None else cond.initial[1],
                "seed": int(r.seed),
                "status": status,
                "started_at": _iso(r.started_at),
                "ended_at": _iso(r.ended_at),
                "n_tasks_done": _count_events(ev, "reached", "skipped"),
                "n_reached": _count_events(ev, "reached"),
                "n_skipped": _count_events(ev, "skipped"),
                "n_interrupted": _interrupted_tasks(g),
                "n_pauses": _pause_episodes(g),
                "n_focus_lost": _count_events(ev, "focus_lost"),
                "missed_ticks": missed,
                **_telemetry(reported.get((r.participant_id, int(r.trial)), {})),
            }
        )
    return pd.DataFrame(rows, columns=[*TRIAL_COLUMNS, *TRIAL_EXTRA_COLUMNS])  # the extras include the telemetry


# A pause that comes less than a second of running after the previous resume is part of
# the same interruption: rapid reconnect/start cycles (a flaky network, a page reloaded
# over and over) are one pause to the experimenter, while every `paused` and `resumed`
# row stays in samples.csv (docs/DATA.md).
PAUSE_MERGE_TICKS = 20


def _pause_episodes(g: pd.DataFrame | None) -> int:
    """trials.csv's `n_pauses`: the trial's interruptions, rapid repeats counted once."""
    if g is None or g.empty:
        return 0
    resumed = np.sort(g.loc[g["event"].str.contains(event_pattern("resumed"), regex=True), "tick"].to_numpy())
    if len(resumed) == 0:
        return 0
    return int(len(resumed) - np.count_nonzero(np.diff(resumed) < PAUSE_MERGE_TICKS))


def _interrupted_tasks(g: pd.DataFrame | None) -> int:
    """Tasks of the trial that were paused and resumed (tasks.csv's `interrupted`)."""
    if g is None or g.empty:
        return 0
    return int(g.loc[g["event"].str.contains(event_pattern("resumed"), regex=True), "task"].nunique())


def _telemetry(m: dict[str, Any]) -> dict[str, Any]:
    def num(k: str) -> float:
        v = m.get(k)
        return float(v) if isinstance(v, (int, float)) else np.nan

    return {
        "fps_p5": num("fps_p5"),
        "fps_p50": num("fps_p50"),
        "webgl_renderer": str(m.get("webgl_renderer", "")),
        "user_agent": str(m.get("user_agent", "")),
        "device_pixel_ratio": num("device_pixel_ratio"),
        "window_width": int(m.get("window_width", 0) or 0),
        "window_height": int(m.get("window_height", 0) or 0),
        "pointer_lock_share": num("pointer_lock_share"),
        "focus_share": num("focus_share"),
    }


def _iso(t: float | None) -> str:
    return "" if t is None or (isinstance(t, float) and np.isnan(t)) else iso_time(t)
