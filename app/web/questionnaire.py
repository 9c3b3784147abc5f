"""The questionnaire a participant answers: their study's instruments (experiments/data/instruments/),
rendered in their language, and the check of a submitted form against them.

A study names instruments by id ("paper", "godspeed", "rosas", "nasa_tlx"); the default
study (participants made one by one) uses the server's questionnaire file, which has the
same shape as the "paper" instrument. An instrument without the participant's language
is shown in its own first language, with a note saying so (docs/DATA.md lists which
translations are published).
"""

from __future__ import annotations

from collections.abc import Mapping

from pydantic import BaseModel, ConfigDict

from app.i18n import t
from app.schemas import QuestionnaireConfig, StudyConfig, refused_character
from app.settings import Settings
from experiments.data.instruments import RenderedInstrument, RenderedItem, check_unique_items, get_instrument


class ShownInstrument(BaseModel):
    model_config = ConfigDict(frozen=True)

    rendered: RenderedInstrument
    fallback_note: str = ""  # set when the instrument has no wording in the participant's language


def _from_config(cfg: QuestionnaireConfig) -> RenderedInstrument:
    items = [
        RenderedItem(
            id=i.id,
            kind=i.kind,
            section="items",
            instructions="",
            label="",
            text=i.text,
            low=i.low_label,
            high=i.high_label,
            labels=[],
            help="",
            values=list(range(1, i.scale + 1)) if i.kind == "likert" else [],
            required=i.required,
        )
        for i in cfg.items
    ]
    return RenderedInstrument(id="file", language="en", title=cfg.title, instructions=cfg.intro, items=items)


def instruments_for(settings: Settings, study: StudyConfig, lang: str) -> list[ShownInstrument]:
    if not study.questionnaire:
        return [ShownInstrument(rendered=_from_config(settings.questionnaire()))]
    found = [get_instrument(name) for name in study.questionnaire]
    check_unique_items(found)
    out = []
    for ins in found:
        if lang in ins.languages:
            out.append(ShownInstrument(rendered=ins.render(lang)))
        else:
            out.append(ShownInstrument(rendered=ins.render(), fallback_note=t("q.no_translation", lang)))
    return out


def check_answers(form: Mapping[str, str], shown: list[ShownInstrument], lang: str) -> tuple[dict[str, str], list[str]]:
    """The answers keyed by item id, and what is wrong with the form (in the participant's language)."""
    answers: dict[str, str] = {}
    errors: list[str] = []
    for ins in shown:
        for item in ins.rendered.items:
            name = item.text or f"{item.low} \u2013 {item.high}"
            raw = (form.get(item.id) or "").strip()
            if item.kind == "text":
                raw = raw.replace("\r\n", "\n")
                if len(raw) > 5000:
                    errors.append(t("q.too_long", lang, item=name))
                elif refused_character(raw) is not None:
                    # NUL, ESC, text-direction overrides...: refused with a message, never stored (docs/RELIABILITY.md)
                    errors.append(t("q.bad_character", lang, item=name))
                elif raw or not item.required:
                    answers[item.id] = raw
                else:
                    errors.append(t("q.missing", lang, item=name))
                continue
            if not raw:
                if item.required:
                    errors.append(t("q.missing", lang, item=name))
                continue
            allowed = {str(v): v for v in item.values}
            if raw not in allowed:
                errors.append(t("q.range", lang, item=name))
                continue
            answers[item.id] = raw
    return answers, errors
