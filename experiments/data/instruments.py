"""Questionnaire instruments as data files (``experiments/data/instruments/*.json``), their
loader, the rendering the participant page needs, scoring and reliability.

An instrument file holds the published items in presentation order (grouped in sections
that share an instruction), each with its kind, anchors, scale and reverse key, the
subscales that score them, the sources, and which languages it has. Text is a mapping
from a language code to the wording; every text has every language the file declares,
so a page never mixes languages. docs/DATA.md describes the format.
"""

from __future__ import annotations

import json
import math
import re
import warnings
from collections.abc import Iterable, Sequence
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from experiments.data.schema import QUESTIONNAIRE_COLUMNS, QUESTIONNAIRE_EXTRA_COLUMNS, InputError

if TYPE_CHECKING:
    import pandas as pd

INSTRUMENTS_DIR = Path(__file__).resolve().parent / "instruments"
#: Below this many complete responses the report flags a subscale's alpha as imprecise.
ALPHA_MIN_N = 30
_LANG = re.compile(r"^[a-z]{2}(-[A-Z]{2})?$")

Text = dict[str, str]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Scale(_Strict):
    """Answer values min, min + step, ..., max (numbers, as the participant sees them)."""

    min: float
    max: float
    step: float = Field(1.0, gt=0)

    @model_validator(mode="after")
    def _grid(self) -> Scale:
        n = (self.max - self.min) / self.step
        if self.max <= self.min or abs(n - round(n)) > 1e-9:
            raise ValueError(f"scale {self.min}..{self.max} in steps of {self.step} is not a grid")
        return self

    def values(self) -> list[int | float]:
        """The answer values, whole numbers as int (so a page shows "3", not "3.0")."""
        n = round((self.max - self.min) / self.step)
        vals = [self.min + i * self.step for i in range(n + 1)]
        return [int(v) if float(v).is_integer() else v for v in vals]

    def parse(self, raw: str) -> float | None:
        """The answer as a number on this scale, or None (empty, not a number, off the grid)."""
        try:
            x = float(str(raw).strip())
        except ValueError:
            return None
        if not math.isfinite(x) or not self.min - 1e-9 <= x <= self.max + 1e-9:
            return None
        k = (x - self.min) / self.step
        return x if abs(k - round(k)) < 1e-9 else None


class Item(_Strict):
    """One question. ``likert``: labelled points (``labels`` per point, or only the anchors);
    ``semantic``: a bipolar pair of adjectives, ``anchors`` low/high and no stem;
    ``slider``: a continuous-looking line with ticks every ``scale.step``; ``text``: free text."""

    id: str = Field(pattern=r"^[a-z0-9_]{1,40}$")
    kind: Literal["likert", "semantic", "slider", "text"]
    label: Text | None = Field(None, description="short title shown above the question (NASA-TLX's subscale name)")
    text: Text | None = Field(None, description="the question; None for a semantic differential pair")
    low: Text | None = Field(None, description="anchor at the scale's minimum")
    high: Text | None = Field(None, description="anchor at the scale's maximum")
    labels: list[Text] | None = Field(None, description="one label per scale point, low to high")
    help: Text | None = Field(None, description="a longer definition the page may show on request")
    scale: Scale | None = None
    required: bool = True
    reverse: bool = Field(False, description="scored as min + max - answer")

    @model_validator(mode="after")
    def _kind_fits(self) -> Item:
        if self.kind == "text":
            if self.scale is not None or self.reverse or self.low or self.high or self.labels:
                raise ValueError(f"item {self.id}: a text item has no scale, anchors or reverse key")
            if not self.text:
                raise ValueError(f"item {self.id}: a text item needs its question")
            return self
        if self.scale is None:
            raise ValueError(f"item {self.id}: a {self.kind} item needs a scale")
        if self.kind == "semantic" and not (self.low and self.high):
            raise ValueError(f"item {self.id}: a semantic differential item needs both anchors")
        if self.kind != "semantic" and not self.text:
            raise ValueError(f"item {self.id}: a {self.kind} item needs its question")
        if self.labels is not None and len(self.labels) != len(self.scale.values()):
            raise ValueError(f"item {self.id}: {len(self.labels)} labels for {len(self.scale.values())} scale points")
        return self

    def texts(self) -> list[Text]:
        return [t for t in (self.label, self.text, self.low, self.high, self.help, *(self.labels or ())) if t]

    def scored(self, raw: str) -> float | None:
        """The item's score for an answer: the number, reversed for reverse-keyed items."""
        if self.scale is None:
            return None
        x = self.scale.parse(raw)
        if x is None:
            return None
        return self.scale.min + self.scale.max - x if self.reverse else x


class Section(_Strict):
    """Items shown under one instruction (the published order is kept)."""

    id: str = Field(pattern=r"^[a-z0-9_]{1,40}$")
    instructions: Text | None = None
    items: list[Item] = Field(min_length=1)


class Subscale(_Strict):
    id: str = Field(pattern=r"^[a-z0-9_]{1,60}$")
    name: Text
    items: list[str] = Field(min_length=1)
    scoring: Literal["mean", "sum"] = "mean"


class Source(_Strict):
    citation: str
    doi: str | None = None
    what: str = Field(description="what of the file this source gives: items, anchors, scoring, a translation")


class MissingLanguage(_Strict):
    language: str = Field(pattern=_LANG.pattern)
    note: str = Field(description="why it is missing and where a published version is to be had")


class Instrument(_Strict):
    """One instrument file (format_version 1)."""

    format_version: Literal[1] = 1
    id: str = Field(pattern=r"^[a-z0-9_]{1,30}$")
    name: Text
    languages: list[str] = Field(min_length=1, description="languages every text of the file has; the first is the default")
    sources: list[Source] = Field(min_length=1)
    missing_languages: list[MissingLanguage] = []
    instructions: Text | None = None
    instructions_published: bool = Field(description="False when the instruction is ours (the published one names another target)")
    notes: str = ""
    sections: list[Section] = Field(min_length=1)
    subscales: list[Subscale] = []

    @model_validator(mode="after")
    def _consistent(self) -> Instrument:
        for lang in self.languages:
            if not _LANG.match(lang):
                raise ValueError(f"bad language code {lang!r} (expected e.g. 'en' or 'ja')")
        items = self.items()
        ids = [i.id for i in items]
        if len(ids) != len(set(ids)):
            raise ValueError("item ids must be unique within an instrument")
        texts: list[Text] = [self.name] + [t for t in (self.instructions,) if t]
        texts += [s.instructions for s in self.sections if s.instructions]
        texts += [s.name for s in self.subscales]
        for item in items:
            texts += item.texts()
        want = set(self.languages)
        for t in texts:
            if set(t) != want:
                raise ValueError(f"text {next(iter(t.values()))!r} has languages {sorted(t)}, the file declares {sorted(want)}")
        by_id = {i.id: i for i in items}
        sub_ids = [s.id for s in self.subscales]
        if len(sub_ids) != len(set(sub_ids)) or set(sub_ids) & set(ids):
            raise ValueError("subscale ids must be unique and differ from item ids")
        for s in self.subscales:
            for i in s.items:
                if i not in by_id:
                    raise ValueError(f"subscale {s.id} lists unknown item {i!r}")
                if by_id[i].kind == "text":
                    raise ValueError(f"subscale {s.id} lists the text item {i!r}")
        if set(self.languages) & {m.language for m in self.missing_languages}:
            raise ValueError("a language cannot be both present and missing")
        return self

    def items(self) -> list[Item]:
        return [i for s in self.sections for i in s.items]

    def item(self, item_id: str) -> Item:
        for i in self.items():
            if i.id == item_id:
                return i
        raise KeyError(item_id)

    def render(self, language: str | None = None) -> RenderedInstrument:
        """The instrument in one language, flattened for a page (items in order)."""
        lang = language or self.languages[0]
        if lang not in self.languages:
            missing = next((m.note for m in self.missing_languages if m.language == lang), "")
            raise InputError(
                f"instrument {self.id!r} has no {lang!r} wording (it has {', '.join(self.languages)})" + (f": {missing}" if missing else "")
            )

        def tr(t: Text | None) -> str:
            return t[lang] if t else ""

        items = []
        for sec in self.sections:
            for n, i in enumerate(sec.items):
                items.append(
                    RenderedItem(
                        id=i.id, kind=i.kind, section=sec.id, instructions=tr(sec.instructions) if n == 0 else "",
                        label=tr(i.label), text=tr(i.text), low=tr(i.low), high=tr(i.high),
                        labels=[tr(x) for x in i.labels] if i.labels else [], help=tr(i.help),
                        values=i.scale.values() if i.scale else [], required=i.required,
                    )
                )  # fmt: skip
        return RenderedInstrument(id=self.id, language=lang, title=tr(self.name), instructions=tr(self.instructions), items=items)


class RenderedItem(_Strict):
    id: str
    kind: Literal["likert", "semantic", "slider", "text"]
    section: str
    instructions: str = Field(description="the section's instruction, on the section's first item only")
    label: str
    text: str
    low: str
    high: str
    labels: list[str]
    help: str
    values: list[int | float] = Field(description="the answer values in order, low to high; empty for text")
    required: bool


class RenderedInstrument(_Strict):
    id: str
    language: str
    title: str
    instructions: str
    items: list[RenderedItem]


# --- loading -------------------------------------------------------------------------


def load_instrument(path: str | Path) -> Instrument:
    """Read and validate one instrument file; InputError names the file and the problem."""
    p = Path(path)
    try:
        raw = json.loads(p.read_text(encoding="utf-8"))
    except OSError as e:
        raise InputError(f"instrument file {p}: cannot read it ({e.strerror})") from None
    except json.JSONDecodeError as e:
        raise InputError(f"instrument file {p}: not valid JSON ({e})") from None
    try:
        return Instrument.model_validate(raw)
    except ValidationError as e:
        err = e.errors()[0]
        where = ".".join(map(str, err["loc"])) or "top level"
        raise InputError(f"instrument file {p}: {where}: {err['msg']}") from None


@cache
def bundled() -> dict[str, Instrument]:
    """The instruments shipped with the platform, by id (paper, godspeed, rosas, nasa_tlx)."""
    out: dict[str, Instrument] = {}
    for p in sorted(INSTRUMENTS_DIR.glob("*.json")):
        ins = load_instrument(p)
        if ins.id != p.stem:
            raise InputError(f"instrument file {p}: id {ins.id!r} differs from the file name")
        out[ins.id] = ins
    check_unique_items(out.values())
    return out


def get_instrument(name: str) -> Instrument:
    """A bundled instrument by id, or an instrument file by path."""
    if name in bundled():
        return bundled()[name]
    if name.endswith(".json"):
        return load_instrument(name)
    raise InputError(f"unknown instrument {name!r}; bundled: {', '.join(bundled())} (or give a path to a .json file)")


def check_unique_items(instruments: Iterable[Instrument]) -> None:
    """Item ids identify the instrument in questionnaire.csv, so they must not repeat."""
    seen: dict[str, str] = {}
    for ins in instruments:
        for i in [*ins.items(), *ins.subscales]:
            if i.id in seen and seen[i.id] != ins.id:
                raise InputError(f"id {i.id!r} is in both {seen[i.id]!r} and {ins.id!r}; ids must be unique across instruments")
            seen[i.id] = ins.id


# --- scoring -------------------------------------------------------------------------
# pandas is imported by the functions that score: the server reads the instruments (its
# study forms) and never scores, and starts a quarter of a second sooner without it.

KEY = ["participant_id", "trial", "condition"]


def score_questionnaire(answers: pd.DataFrame, instruments: Iterable[Instrument] | None = None) -> pd.DataFrame:
    """questionnaire.csv with scores: every answer row (``row_type`` item) gets the
    instrument its item belongs to and its score; after each (participant, trial) come
    rows of ``row_type`` subscale, one per subscale of each instrument answered there.

    Rows of ``row_type`` subscale in ``answers`` (a re-read export) are dropped and
    recomputed. A subscale's score is empty unless all its items have a score.
    """
    import pandas as pd

    ins = list(bundled().values() if instruments is None else instruments)
    check_unique_items(ins)
    cols = [*QUESTIONNAIRE_COLUMNS, *QUESTIONNAIRE_EXTRA_COLUMNS]
    missing = [c for c in QUESTIONNAIRE_COLUMNS if c not in answers.columns]
    if missing:
        raise ValueError(f"questionnaire.csv: frame lacks column(s) {', '.join(missing)}")
    if "row_type" in answers.columns:
        answers = answers[answers["row_type"].fillna("item").replace("", "item") == "item"]
    a = answers[list(QUESTIONNAIRE_COLUMNS)].copy()
    if a.empty:
        return pd.DataFrame({c: pd.Series(dtype=float if c == "score" else object) for c in cols})
    where = {i.id: (x, i) for x in ins for i in x.items()}
    found = [where.get(str(item)) for item in a["item"]]
    a["instrument"] = [f[0].id if f else "" for f in found]
    a["row_type"] = "item"
    a["score"] = [(f[1].scored(str(ans)) if f else None) for f, ans in zip(found, a["answer"].fillna(""))]
    a["score"] = a["score"].astype(float)
    by_id = {x.id: x for x in ins}
    subs = []
    for (pid, trial), g in a.groupby(["participant_id", "trial"], sort=False):
        scores = dict(zip(g["item"].astype(str), g["score"]))
        cond = g["condition"].iloc[0]
        for ins_id in dict.fromkeys(x for x in g["instrument"] if x):
            for s in by_id[ins_id].subscales:
                vals = [scores.get(i, math.nan) for i in s.items]
                ok = all(v is not None and not math.isnan(v) for v in vals)
                value = (float(np.mean(vals)) if s.scoring == "mean" else float(np.sum(vals))) if ok else math.nan
                subs.append({"participant_id": pid, "trial": trial, "condition": cond, "item": s.id, "answer": "",
                             "instrument": ins_id, "row_type": "subscale", "score": value})  # fmt: skip
    out = pd.concat([a, pd.DataFrame(subs, columns=cols)], ignore_index=True) if subs else a
    # Each submission's items, then its subscales; submissions in their first-seen order.
    first = {k: n for n, k in enumerate(dict.fromkeys(zip(a["participant_id"], a["trial"])))}
    order = np.lexsort((
        np.arange(len(out)), (out["row_type"] == "subscale").to_numpy(),
        np.array([first[k] for k in zip(out["participant_id"], out["trial"])]),
    ))
    return out.iloc[order].reset_index(drop=True)[cols]


def reliability(scored: pd.DataFrame, instruments: Iterable[Instrument] | None = None) -> dict[str, dict[str, Any]]:
    """Cronbach's alpha (pingouin, listwise) per multi-item subscale answered in ``scored``.

    Each questionnaire submission (participant x trial) is one response. A participant
    answers after each trial, so responses are not independent; the report says so.
    """
    import pandas as pd
    import pingouin

    ins = list(bundled().values() if instruments is None else instruments)
    items = scored[scored.get("row_type", pd.Series("item", index=scored.index)) == "item"]
    out: dict[str, dict[str, Any]] = {}
    for x in ins:
        mine = items[items["instrument"] == x.id]
        if mine.empty:
            continue
        wide = mine.pivot_table(index=["participant_id", "trial"], columns="item", values="score", aggfunc="first")
        for s in x.subscales:
            k = len(s.items)
            res: dict[str, Any] = {
                "instrument": x.id,
                "name": s.name[x.languages[0]],
                "k": k,
                "alpha": None,
                "ci_low": None,
                "ci_high": None,
            }
            present = [i for i in s.items if i in wide.columns]
            complete = wide[present].dropna() if len(present) == k else wide.iloc[0:0]
            res["n"] = int(len(complete))
            if k < 2:
                res["warning"] = "single item: alpha does not apply"
            elif res["n"] < 3:
                res["warning"] = f"only {res['n']} complete responses: alpha not computed"
            else:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")  # zero variance: alpha is then NaN, reported as None
                    alpha, ci = pingouin.cronbach_alpha(data=complete, nan_policy="listwise")
                res["alpha"] = float(alpha) if math.isfinite(alpha) else None
                res["ci_low"], res["ci_high"] = (float(ci[0]), float(ci[1])) if np.all(np.isfinite(ci)) else (None, None)
                if res["alpha"] is None:
                    res["warning"] = "alpha undefined (an item or the total has no variance)"
                elif res["n"] < ALPHA_MIN_N:
                    res["warning"] = f"n = {res['n']} < {ALPHA_MIN_N}: alpha is imprecise (see its 95 % CI)"
            out[s.id] = res
    return out


def subscale_table(scored: pd.DataFrame, order: Sequence[str]) -> dict[str, dict[str, dict[str, Any]]]:
    """Per subscale, n / mean / SD of its scores by condition (conditions in ``order``)."""
    import pandas as pd

    subs = scored[scored.get("row_type", pd.Series("", index=scored.index)) == "subscale"].dropna(subset=["score"])
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for sid, g in subs.groupby("item", sort=False):
        row = {}
        for c in order:
            v = g.loc[g["condition"] == c, "score"].to_numpy(float)
            if v.size:
                row[c] = {"n": int(v.size), "mean": float(v.mean()), "sd": float(v.std(ddof=1)) if v.size > 1 else None}
        out[str(sid)] = row
    return out
