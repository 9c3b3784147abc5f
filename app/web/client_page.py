"""The participant's page /p/{token}: our own client (static/client/), drawing the field itself.

The page is one HTML document with its configuration as inert JSON (no inline script, so
the strict policy of every other page holds): the scene and kinematics of app/scene.py,
the close codes after which it must not reconnect (`app.live.wire.CloseCode`), how it
batches its reports of what it drew, and its
texts in both languages (app/i18n.py). The token stays in the URL, which the page reads.
"""

from __future__ import annotations

from typing import Any

from fastapi import Request
from fastapi.responses import Response

from app.i18n import LANGUAGES, catalogue, t
from app.live.wire import DRAWN_BATCH, DRAWN_BATCH_S, CloseCode
from app.scene import scene_description
from app.web.pages import templates


def client_config(request: Request) -> dict[str, Any]:
    settings = request.app.state.settings
    return {
        "closeFinal": [int(c) for c in CloseCode],
        "drawnBatch": {"n": DRAWN_BATCH, "s": DRAWN_BATCH_S},
        "texts": {lang: catalogue(lang, "js.") for lang in LANGUAGES},
        "scene": scene_description(settings.field).model_dump(mode="json"),
    }


def participant_client(request: Request, lang: str) -> Response:
    return templates.TemplateResponse(
        request,
        "participant_client.html",
        {"lang": lang, "config": client_config(request), "view_label": t("js.view_label", lang)},
        headers={"Cache-Control": "no-store"},
    )
