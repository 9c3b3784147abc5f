"""What the participant's page shows, as the key websocket's messages: screens and progress.

The words come from `app.i18n` in the participant's language; each screen also carries
the page script's own few words (`texts`), so the page never mixes languages.
"""

from __future__ import annotations

from typing import Any

from app.flow import ParticipantFlow, SessionStatus, StepKind
from app.i18n import catalogue, t

INSTRUCTION_KEYS: dict[StepKind, tuple[str, list[str]]] = {
    StepKind.FAMILIARIZATION: ("fam.title", ["fam.1", "fam.2", "fam.3"]),
    StepKind.PRACTICE: ("practice.title", ["practice.1", "practice.2"]),
    StepKind.TRIAL: ("trial.title", ["trial.1", "trial.2", "trial.3"]),
}
# The lines that name the keyboard and the mouse, and what a headset's screen says instead
# (None: nothing; its panel ends with how to go on, the trigger: static/client/xr.js).
HEADSET_LINES: dict[str, str | None] = {"fam.2": "vr.fam.2", "fam.3": "vr.fam.3", "ready": None, "paused.ready": None}


def _lines(keys: list[str], lang: str) -> dict[str, list[str]]:
    vr = [HEADSET_LINES.get(k, k) for k in keys]
    return {"lines": [t(k, lang) for k in keys], "vr_lines": [t(k, lang) for k in vr if k is not None]}


def _screen(screen: str, title: str, lines: list[str], lang: str) -> dict[str, Any]:
    return {"type": "screen", "screen": screen, "title": title, "lines": lines, "button": None, "progress": "",
            "lang": lang, "texts": catalogue(lang, "js.")}  # fmt: skip


# Screens of a page that must not reconnect (it is closed with a CloseCode after them).
def taken_over(lang: str) -> dict[str, Any]:
    return _screen("takeover", t("takeover.title", lang), [t("takeover.1", lang), t("takeover.2", lang)], lang)


def refused_elsewhere(lang: str) -> dict[str, Any]:
    """Another server keeps this participant (the ``refuse`` rule across servers)."""
    return _screen("refused", t("refused.title", lang), [t("refused.1", lang), t("refused.2", lang)], lang)


def ended(lang: str) -> dict[str, Any]:
    return _screen("end", t("ended.title", lang), [t("ended.1", lang)], lang)


def progress_text(flow: ParticipantFlow) -> str:
    st, lang = flow.step, flow.record.lang
    n_trials = len(flow.record.conditions)
    if st.kind is StepKind.QUESTIONNAIRE:
        return t("progress.questionnaire", lang, n=st.trial, total=n_trials)
    if st.kind is StepKind.END:
        return t("progress.finished", lang)
    if st.kind is StepKind.PREFLIGHT:
        return t("progress.preflight", lang)
    if flow.phase is None:
        return ""
    run = flow.phase.run
    n = len(run.targets)
    i = min(run.task_index + 1, n)
    if st.kind is StepKind.TRIAL:
        return t("progress.trial", lang, n=st.trial, total=n_trials, i=i, k=n)
    return t(f"progress.{st.kind}", lang, i=i, k=n)


def screen_message(flow: ParticipantFlow, override: str | None = None) -> dict[str, Any]:
    """The page's screen for the flow's status (or `override`: "refused")."""
    screen = override or str(flow.status)
    st, token, lang = flow.step, flow.record.token, flow.record.lang
    msg = _screen(screen, "", [], lang)
    msg.update(progress=progress_text(flow), phase=str(st.kind), trial=st.trial)
    if screen == SessionStatus.INSTRUCTIONS and st.kind in INSTRUCTION_KEYS:
        title_key, line_keys = INSTRUCTION_KEYS[st.kind]
        title = t(title_key, lang, n=st.trial, total=len(flow.record.conditions))
        msg.update(title=title, **_lines([*line_keys, "ready"], lang), button=t("button.start", lang))
    elif screen == SessionStatus.PAUSED:
        text = _lines(["paused.1", "paused.2", "paused.ready"], lang)
        if st.kind is not StepKind.FAMILIARIZATION:
            for lines in text.values():
                lines[1] += " " + t("paused.robot", lang)
        msg.update(title=t("paused.title", lang), **text, button=t("button.continue", lang))
    elif screen == SessionStatus.PREFLIGHT:
        s = flow.study
        lines = [t("preflight.1", lang), t("preflight.2", lang, w=s.min_width, h=s.min_height), t("preflight.3", lang)]
        if flow.preflight_failed:  # a retry: why the last one failed, and how many are left
            why = " ".join(
                t(f"screened.{f}", lang, w=s.min_width, h=s.min_height, fps=f"{flow.preflight_fps:.0f}", min=f"{s.min_fps:g}")
                for f in flow.preflight_failed
            )
            left = s.preflight_attempts - flow.preflight_tries
            lines = [t("preflight.retry", lang, reasons=why, left=left)] + lines[1:2]
        msg.update(
            title=t("preflight.title", lang),
            button=t("button.preflight", lang),
            lines=lines,
            measuring=t("preflight.measuring", lang),
            use_keyboard=t("preflight.use_keyboard", lang),
        )
    elif screen == SessionStatus.QUESTIONNAIRE:
        msg.update(title=t("questionnaire.title", lang), lines=[t("questionnaire.1", lang)], url=f"/p/{token}/questionnaire/{st.trial}")
    elif screen in (SessionStatus.END, SessionStatus.CONSENT):
        # Our own pages show the end (with its code) and the consent.
        msg.update(title=t("end.title", lang) if screen == SessionStatus.END else t("consent.title", lang), url=f"/p/{token}")
    elif screen == "storage":
        msg.update(title=t("storage.title", lang), lines=[t("storage.1", lang), t("storage.2", lang)])
    elif screen == "refused":
        msg.update(title=t("refused.title", lang), lines=[t("refused.1", lang), t("refused.2", lang)])
    return msg


def progress_message(flow: ParticipantFlow) -> dict[str, Any]:
    return {"type": "progress", "progress": progress_text(flow)}
