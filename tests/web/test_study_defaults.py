"""A study's defaults have one home, `StudyConfig` (app/schemas.py): the new-study form shows them
and `hai study add` applies them, both read from the model. Changing a default in the model
changes both, which a default written again in the form or the CLI would not follow."""

from __future__ import annotations

import importlib
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest
from typer.testing import CliRunner

import app.cli.study as study_cli
from app.cli.common import load_settings, open_store
from app.schemas import StudyConfig, parse_rotation, study_defaults
from app.web.admin_studies import new_study_values

# Every default that the form or the CLI could write down again, each changed to another valid value.
OTHER = {
    "rotation": parse_rotation("RW,psi=0.01"),
    "quota_per_row": 7,
    "skip_familiarization": True,
    "skip_practice": True,
    "questionnaire": ["godspeed", "rosas"],
    "consent": False,
    "consent_text": "Do you agree?",
    "preflight": False,
    "min_fps": 24.0,
    "min_width": 1024,
    "min_height": 600,
    "preflight_attempts": 5,
    "time_limit_min": 45.5,
    "lang": "ja",
    "pilot": True,
}
CODES = ("completion_code", "no_consent_code", "screened_out_code")  # None by default: the store generates them


def _form_expected(d: dict[str, Any]) -> dict[str, str]:
    """What the form must show for defaults `d`, written out by hand."""
    out = {
        "rotation": "; ".join(",".join(c.spec() for c in row) for row in d["rotation"]),
        "quota_per_row": "" if d["quota_per_row"] is None else str(d["quota_per_row"]),
        "questionnaire": ",".join(d["questionnaire"]),
        "consent_text": d["consent_text"],
        "min_fps": f"{d['min_fps']:g}",
        "min_width": str(d["min_width"]),
        "min_height": str(d["min_height"]),
        "preflight_attempts": str(d["preflight_attempts"]),
        "time_limit_min": "" if d["time_limit_min"] is None else f"{d['time_limit_min']:g}",
        "lang": d["lang"],
        "redirect_url": "",
        **{c: "" for c in CODES},
    }
    return out | {k: "on" for k in ("pilot", "consent", "preflight", "skip_familiarization", "skip_practice") if d[k]}


def _study_added_with_no_option(module: ModuleType, data: Path) -> StudyConfig:
    res = CliRunner().invoke(module.study_app, ["add", "plain", "--data", str(data), "--create", "--base-url", "http://127.0.0.1:9"])
    assert res.exit_code == 0, res.output
    store = open_store(load_settings(data=data))
    try:
        rec = store.study("plain")
    finally:
        store.close()
    assert rec is not None
    return rec.config


def _assert_follows(d: dict[str, Any], module: ModuleType, data: Path) -> None:
    values = new_study_values()
    assert values == _form_expected(d)
    made = _study_added_with_no_option(module, data)
    for k, v in d.items():
        if k not in CODES and k != "status":
            assert getattr(made, k) == v, k
    assert all(getattr(made, c) for c in CODES)  # generated, as documented


@pytest.fixture
def other_defaults(monkeypatch: pytest.MonkeyPatch) -> Iterator[ModuleType]:
    """StudyConfig with the defaults of OTHER, and `hai study add` re-read against it."""
    for k, v in OTHER.items():
        field = StudyConfig.model_fields[k]
        if field.default_factory is not None:
            monkeypatch.setattr(field, "default_factory", lambda v=v: list(v))
        else:
            monkeypatch.setattr(field, "default", v)
    StudyConfig.model_rebuild(force=True)
    try:
        yield importlib.reload(study_cli)
    finally:
        monkeypatch.undo()
        StudyConfig.model_rebuild(force=True)
        importlib.reload(study_cli)


def test_the_form_and_the_cli_start_from_the_models_defaults(tmp_path: Path) -> None:
    d = study_defaults()
    assert d["questionnaire"] == ["paper"] and d["consent"] and d["preflight"] and d["time_limit_min"] == 60.0
    _assert_follows(d, study_cli, tmp_path / "data")


def test_a_default_changed_in_the_model_reaches_the_form_and_the_cli(other_defaults: ModuleType, tmp_path: Path) -> None:
    d = study_defaults()
    assert {k: d[k] for k in OTHER} == OTHER
    _assert_follows(d, other_defaults, tmp_path / "data")


def test_the_model_is_back_to_its_own_defaults_after_the_change() -> None:
    # Guards the fixture: the other tests of the session must see the real defaults.
    assert StudyConfig(name="x").time_limit_min == 60.0 and study_cli.DEFAULTS["time_limit_min"] == 60.0
