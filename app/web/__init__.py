"""The web side: participant and experimenter routes, forms, pages, access control, headers.

`app.web.app.create_app` builds the one FastAPI application with the store and the
live runtime inside; the routes reach them through `deps`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from app.web.app import create_app

__all__ = ["create_app"]


def __getattr__(name: str) -> Any:
    # Built on first use: `hai serve` checks its address with app.web.security before the
    # application's imports (about a second), so a refused address is refused at once.
    if name == "create_app":
        from app.web.app import create_app

        return create_app
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
