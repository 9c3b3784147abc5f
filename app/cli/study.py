"""`hai study add|list|show|edit|pause|close|open`: online studies with one link for a
recruitment platform (docs/PROTOCOL.md)."""

from __future__ import annotations

import json
from pathlib import Path

import typer
from pydantic import ValidationError

from app.cli.address import links_base
from app.cli.common import BASE_URL_OPT, CREATE_OPT, DATA_OPT, DB_URL_OPT, fail, human_errors, load_settings, open_store
from app.schemas import study_defaults

study_app = typer.Typer(help="Create, list, change, pause and close online studies (one link for every participant).", no_args_is_help=True)

#: StudyConfig's fields as the command line names them (errors name the flag at fault).
STUDY_FLAGS = {
    "name": "NAME", "rotation": "--conditions", "quota_per_row": "--quota", "completion_code": "--completion-code",
    "no_consent_code": "--no-consent-code", "screened_out_code": "--screened-out-code", "redirect_url": "--redirect-url",
    "min_fps": "--min-fps", "min_width": "--min-width", "min_height": "--min-height", "preflight_attempts": "--preflight-attempts",
    "time_limit_min": "--time-limit", "consent_text": "--consent-file", "lang": "--lang", "questionnaire": "--questionnaire",
    "status": "the status", "": "the study",
}  # fmt: skip
#: `hai study add`'s defaults: the model's (StudyConfig is their one home), never written again here.
DEFAULTS = study_defaults()
MIN_FPS_HELP = "preflight: frames per second the field scene must reach, counted over a fixed window once the scene is drawn"


@study_app.command("add")
def study_add(
    name: str = typer.Argument(..., metavar="NAME", help="the study's name: letters, digits, _ and -"),
    conditions: str | None = typer.Option(
        None,
        help="rotation rows separated by ';', each a list of conditions, e.g. 'psi=0.001,RW;RW,psi=0.001' "
        "(default: the paper's balanced rotation, 4 rows of 3 trials)",
    ),
    quota: int | None = typer.Option(DEFAULTS["quota_per_row"], "--quota", help="participants per rotation row (default: no cap)"),
    completion_code: str | None = typer.Option(DEFAULTS["completion_code"], "--completion-code", help="default: generated"),
    no_consent_code: str | None = typer.Option(DEFAULTS["no_consent_code"], "--no-consent-code", help="default: generated"),
    screened_out_code: str | None = typer.Option(DEFAULTS["screened_out_code"], "--screened-out-code", help="default: generated"),
    redirect_url: str | None = typer.Option(
        DEFAULTS["redirect_url"], "--redirect-url", help="where the end page sends the participant; {code} is replaced"
    ),
    pilot: bool = typer.Option(DEFAULTS["pilot"], "--pilot/--no-pilot", help="a pilot: kept out of `hai analyze` unless --include-pilot"),
    lang: str = typer.Option(DEFAULTS["lang"], "--lang", help="en or ja (a link's ?lang= overrides it)"),
    questionnaire: str = typer.Option(
        ",".join(DEFAULTS["questionnaire"]), "--questionnaire", help="instrument ids, comma-separated: paper, godspeed, rosas, nasa_tlx"
    ),
    consent_file: Path | None = typer.Option(None, "--consent-file", help="Markdown file with the consent text (default: a generic text)"),
    no_consent: bool = typer.Option(not DEFAULTS["consent"], "--no-consent/--consent", help="no consent page (consent taken elsewhere)"),
    no_preflight: bool = typer.Option(not DEFAULTS["preflight"], "--no-preflight/--preflight", help="no browser check"),
    min_fps: float = typer.Option(DEFAULTS["min_fps"], "--min-fps", help=MIN_FPS_HELP),
    min_width: int = typer.Option(DEFAULTS["min_width"], "--min-width", help="preflight: window width in CSS pixels"),
    min_height: int = typer.Option(DEFAULTS["min_height"], "--min-height", help="preflight: window height in CSS pixels"),
    preflight_attempts: int = typer.Option(
        DEFAULTS["preflight_attempts"],
        "--preflight-attempts",
        help="preflight checks a participant may run before a failure screens them out",
    ),
    time_limit: float | None = typer.Option(
        DEFAULTS["time_limit_min"], "--time-limit", help="minutes of inactivity after which a participant times out"
    ),
    no_familiarization: bool = typer.Option(DEFAULTS["skip_familiarization"], "--no-familiarization/--familiarization"),
    no_practice: bool = typer.Option(DEFAULTS["skip_practice"], "--no-practice/--practice"),
    data: Path | None = DATA_OPT,
    database_url: str | None = DB_URL_OPT,
    base_url: str | None = BASE_URL_OPT,
    create: bool = CREATE_OPT,
) -> None:
    """Create a study; its link (…/s/TOKEN) is the last line printed."""
    from app.schemas import StudyConfig
    from app.store import StoreError
    from experiments.data.instruments import get_instrument
    from experiments.data.schema import InputError

    settings = load_settings(data=data, database_url=database_url)
    consent_text = DEFAULTS["consent_text"]
    if consent_file is not None:
        try:
            consent_text = consent_file.read_text(encoding="utf-8")
        except OSError as e:
            fail(f"--consent-file {consent_file}: {e.strerror}")
    try:
        cfg = StudyConfig(
            name=name, **({} if conditions is None else {"rotation": conditions}), quota_per_row=quota, completion_code=completion_code,
            no_consent_code=no_consent_code, screened_out_code=screened_out_code, redirect_url=redirect_url, pilot=pilot,
            lang=lang, questionnaire=questionnaire, consent=not no_consent, consent_text=consent_text,
            preflight=not no_preflight, min_fps=min_fps, min_width=min_width, min_height=min_height, preflight_attempts=preflight_attempts,
            time_limit_min=time_limit, skip_familiarization=no_familiarization, skip_practice=no_practice,
        )  # fmt: skip
    except ValidationError as e:
        fail(human_errors(e, STUDY_FLAGS))
    missing = []
    try:
        for ins in cfg.questionnaire:
            found = get_instrument(ins)
            if cfg.lang not in found.languages:
                missing.append(found.id)
    except InputError as e:
        fail(str(e))
    store = open_store(settings, create=create)
    try:
        rec = store.create_study(cfg)
    except StoreError as e:
        fail(str(e))
    finally:
        store.close()
    c = rec.config
    typer.echo(f"study {rec.id}: {len(c.rotation)} rotation rows of {c.n_trials} trials" + (" (pilot)" if c.pilot else ""), err=True)
    typer.echo(f"  codes: completion {c.completion_code}, no consent {c.no_consent_code}, screened out {c.screened_out_code}", err=True)
    if missing:
        typer.echo(f"  note: {', '.join(missing)} has no '{c.lang}' wording; participants see it in its own language", err=True)
    typer.echo(rec.link(links_base(settings, base_url)))


@study_app.command("list")
def study_list(data: Path | None = DATA_OPT, base_url: str | None = BASE_URL_OPT, database_url: str | None = DB_URL_OPT) -> None:
    """List the studies with their status, participants' lifecycle counts and link."""
    from collections import Counter

    from app.cli.data import aligned

    settings = load_settings(data=data, database_url=database_url)
    store = open_store(settings)
    try:
        studies = store.list_studies()
        counts = Counter((p.study, p.lifecycle) for p in store.list_participants())
    finally:
        store.close()
    base = links_base(settings, base_url)
    table = [("Study", "Status", "Lang", "Participants", "Link")]
    for s in studies:
        mine = {life: n for (sid, life), n in counts.items() if sid == s.id}
        summary = ", ".join(f"{life} {n}" for life, n in sorted(mine.items())) or "no participants"
        table.append((s.id, s.config.status + (" pilot" if s.config.pilot else ""), s.config.lang, summary, s.link(base)))
    typer.echo(aligned(table))


@study_app.command("edit")
def study_edit(
    name: str = typer.Argument(..., metavar="NAME"),
    quota: int | None = typer.Option(None, "--quota", help="participants per rotation row; 0: no cap"),
    completion_code: str | None = typer.Option(None, "--completion-code"),
    no_consent_code: str | None = typer.Option(None, "--no-consent-code"),
    screened_out_code: str | None = typer.Option(None, "--screened-out-code"),
    redirect_url: str | None = typer.Option(None, "--redirect-url", help="with {code} where the code goes; '' removes it"),
    min_fps: float | None = typer.Option(None, "--min-fps", help=MIN_FPS_HELP),
    min_width: int | None = typer.Option(None, "--min-width"),
    min_height: int | None = typer.Option(None, "--min-height"),
    preflight_attempts: int | None = typer.Option(None, "--preflight-attempts"),
    time_limit: float | None = typer.Option(None, "--time-limit", help="minutes of inactivity; 0: no limit"),
    consent_file: Path | None = typer.Option(None, "--consent-file", help="Markdown file with the new consent text"),
    lang: str | None = typer.Option(None, "--lang"),
    data: Path | None = DATA_OPT,
) -> None:
    """Change a running study: what participants read or are judged by, its codes and quota.
    Each change is logged with its time and shown by `hai study show` and the Studies page;
    participants already past a step keep what they got (the rotation and the steps never change)."""
    changes: dict[str, object] = {k: v for k, v in {
        "quota_per_row": (quota or None) if quota is not None else None, "completion_code": completion_code,
        "no_consent_code": no_consent_code, "screened_out_code": screened_out_code, "redirect_url": redirect_url,
        "min_fps": min_fps, "min_width": min_width, "min_height": min_height, "preflight_attempts": preflight_attempts,
        "time_limit_min": (time_limit or None) if time_limit is not None else None, "lang": lang,
    }.items() if v is not None or (k == "quota_per_row" and quota == 0) or (k == "time_limit_min" and time_limit == 0)}  # fmt: skip
    if consent_file is not None:
        try:
            changes["consent_text"] = consent_file.read_text(encoding="utf-8")
        except OSError as e:
            fail(f"--consent-file {consent_file}: {e.strerror}")
    if not changes:
        fail("nothing to change: give at least one option (hai study edit --help)")
    _change(name, changes, data)


def _change(name: str, changes: dict[str, object], data: Path | None) -> None:
    from app.store import StoreError

    store = open_store(load_settings(data=data))
    try:
        _rec, diff = store.edit_study(name, changes, "cli")
    except StoreError as e:
        fail(str(e))
    except ValidationError as e:
        fail(human_errors(e, STUDY_FLAGS))
    except ValueError as e:
        fail(str(e))
    finally:
        store.close()
    if not diff:
        typer.echo(f"study {name}: unchanged", err=True)
    for field, (old, new) in diff.items():
        shown = lambda v: f"{len(v)} characters" if isinstance(v, str) and len(v) > 60 else json.dumps(v)  # noqa: E731
        typer.echo(f"study {name}: {field} {shown(old)} -> {shown(new)}")


@study_app.command("pause")
def study_pause(name: str = typer.Argument(..., metavar="NAME"), data: Path | None = DATA_OPT) -> None:
    """Stop taking new participants for now (the link says so); those under way go on."""
    _change(name, {"status": "paused"}, data)


@study_app.command("close")
def study_close(name: str = typer.Argument(..., metavar="NAME"), data: Path | None = DATA_OPT) -> None:
    """End recruitment (the link says the study is closed); those under way can still finish."""
    _change(name, {"status": "closed"}, data)


@study_app.command("open")
def study_open(name: str = typer.Argument(..., metavar="NAME"), data: Path | None = DATA_OPT) -> None:
    """Take new participants again (after pause or close)."""
    _change(name, {"status": "open"}, data)


@study_app.command("show")
def study_show(name: str = typer.Argument(..., metavar="NAME"), data: Path | None = DATA_OPT) -> None:
    """A study's settings and every change made to it since its creation, with the time."""
    import time

    store = open_store(load_settings(data=data))
    try:
        rec = store.study(name)
        changes = store.study_changes(name) if rec is not None else []
    finally:
        store.close()
    if rec is None:
        fail(f"no study {name!r}")
    for k, v in rec.config.model_dump(mode="json", exclude={"rotation", "consent_text"}).items():
        typer.echo(f"{k}: {json.dumps(v)}")
    typer.echo(f"rotation: {rec.config.rotation_text()}")
    typer.echo(f"consent_text: {len(rec.config.consent_text)} characters")
    typer.echo(f"created: {time.strftime('%Y-%m-%d %H:%M:%S', time.localtime(rec.created_at))}")
    for c in changes:
        when = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(c["at"]))
        typer.echo(f"changed {when} ({c['by']}): {c['field']} {json.dumps(c['old'])[:60]} -> {json.dumps(c['new'])[:60]}")


def register(app: typer.Typer) -> None:
    app.add_typer(study_app, name="study")
