"""The live side: keeps time, sockets and views, and carries out what the flow returns.

One asyncio loop runs every participant's drift-free 20 Hz ticker (`session`), their key
websocket (`keysocket`) and 3D view (`view`, through `proxy` to viser). No database call
runs on that loop: a participant is read once in a worker thread when they load
(`runtime`), and rows and operations go to the store's writer thread.
"""

from app.live.runtime import Runtime
from app.live.session import LiveSession
from app.live.wire import CLIENT_MESSAGE, CloseCode, LiveSnapshot

__all__ = ["CLIENT_MESSAGE", "CloseCode", "LiveSession", "LiveSnapshot", "Runtime"]
