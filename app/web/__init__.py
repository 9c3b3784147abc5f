"""The web side: participant and experimenter routes, forms, pages, access control, headers.

`app.web.app.create_app` builds the one FastAPI application with the store and the
live runtime inside; the routes reach them through `deps`.
"""

from app.web.app import create_app

__all__ = ["create_app"]
