"""A logged trial as a viser scene recording (a `.viser` file), built with the participant's own scene.

The scene is `app.live.view.ParticipantScene`, the code that draws the live participant
view, built on the broadcast scene of a private, loopback-only `viser.ViserServer` whose
scene serializer records every message; `insert_sleep` spaces the ticks at their logged
times (t - t of the first row), so time 0 of the recording is the trial's first tick and a
pause in the trial is a pause in the recording. Two views of the same trial:

- ``first-person``: the camera is the participant's eye, written every tick as the live
  view writes it (eye height, 90 degrees horizontal for a 16:9 viewer);
- ``top-down``: an oblique view of the whole field from above the south wall, with the
  participant drawn as an avatar (body, nose towards its heading, and a frustum of its view).

viser's client plays the file (``?playbackPath=<url of the file>``, docs/REPLAY.md).
"""

from __future__ import annotations

import contextlib
import io
import math
import threading
from collections.abc import Callable
from typing import TypeVar

import numpy as np
import viser
import viser.transforms as vtf
from viser import _messages
from viser.infra import StateSerializer

from app.live.view import EYE_HEIGHT, H_FOV, ParticipantScene, horizontal_to_vertical_fov, yaw_wxyz
from app.replay import VIEWS, View
from app.replay.trace import Trace
from model.geometry import Pose
from model.params import FieldConfig
from model.tasks import kind_of

T = TypeVar("T")

#: The viewer's aspect the first-person field of view is set for (the Replay page's frames are 16:9).
ASPECT = (16, 9)
AVATAR = (31, 111, 235)  # the blue of the 2D views
AVATAR_RADIUS, AVATAR_HEIGHT = 0.22, 1.7

# One recording at a time per process: viser's websocket server and the serializer are
# thread-safe, but a recording is a few thousand messages and gains nothing from company.
_LOCK = threading.Lock()


class RecordedCamera:
    """The camera `ParticipantScene.set_camera` writes, as broadcast messages the serializer records.

    (A `viser.CameraHandle` belongs to one connected client; a recording has none. viser's
    public `initial_camera` sends only "initial" poses, which a viewer applies once.)
    """

    def __init__(self, server: viser.ViserServer) -> None:
        # viser 1.1 has no public broadcast for non-initial camera messages; its own
        # InitialCameraConfig queues through the same websocket server.
        self._queue = server._websock_server.queue_message  # type: ignore[attr-defined]
        self.image_width, self.image_height = ASPECT
        self._fov = 0.0

    def _set(self, message: _messages.Message) -> None:
        self._queue(message)

    up_direction = property(None, lambda self, v: self._set(_messages.SetCameraUpDirectionMessage(_vec(v))))
    near = property(None, lambda self, v: self._set(_messages.SetCameraNearMessage(float(v))))
    far = property(None, lambda self, v: self._set(_messages.SetCameraFarMessage(float(v))))
    position = property(None, lambda self, v: self._set(_messages.SetCameraPositionMessage(_vec(v))))
    look_at = property(None, lambda self, v: self._set(_messages.SetCameraLookAtMessage(_vec(v))))

    @property
    def fov(self) -> float:
        return self._fov

    @fov.setter
    def fov(self, value: float) -> None:
        self._fov = float(value)
        self._set(_messages.SetCameraFovMessage(self._fov))


def _vec(v: object) -> tuple[float, float, float]:
    x, y, z = (float(c) for c in np.asarray(v, dtype=float).reshape(3))
    return (x, y, z)


def _field(trace: Trace) -> FieldConfig:
    f = trace.field
    keys = ("width", "height", "poles", "home", "object_offset")
    return FieldConfig(**{k: f[k] for k in keys if k in f})


def _target(name: str) -> str | None:
    return name if kind_of(name) is not None else None


def _view_wxyz(yaw: float) -> tuple[float, float, float, float]:
    """A frustum's orientation (OpenCV: +z forward, +y down) looking horizontally along `yaw`."""
    forward = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    down = np.array([0.0, 0.0, -1.0])
    right = np.cross(down, forward)
    w, x, y, z = vtf.SO3.from_matrix(np.stack([right, down, forward], axis=1)).wxyz
    return (float(w), float(x), float(y), float(z))


class _Avatar:
    def __init__(self, server: viser.ViserServer) -> None:
        sc = server.scene
        self.body = sc.add_frame("/hai/participant", show_axes=False)
        sc.add_cylinder(
            "/hai/participant/body", radius=AVATAR_RADIUS, height=AVATAR_HEIGHT, color=AVATAR, position=(0, 0, AVATAR_HEIGHT / 2)
        )
        sc.add_box("/hai/participant/nose", color=(15, 15, 15), dimensions=(0.14, 0.1, 0.1), position=(AVATAR_RADIUS, 0, EYE_HEIGHT))
        self.view = sc.add_camera_frustum(
            "/hai/participant_view",
            fov=horizontal_to_vertical_fov(H_FOV, ASPECT[0] / ASPECT[1]),
            aspect=ASPECT[0] / ASPECT[1],
            scale=0.6,
            color=AVATAR,
            thickness=2.0,
            thickness_units="screen",
        )

    def move(self, x: float, y: float, yaw: float, face_yaw: float) -> None:
        self.body.position = (x, y, 0.0)
        self.body.wxyz = yaw_wxyz(yaw)
        self.view.position = (x, y, EYE_HEIGHT)
        self.view.wxyz = _view_wxyz(face_yaw)


def record(trace: Trace, view: View = "first-person") -> bytes:
    """The trial as a `.viser` recording of `view` (see the module docstring)."""
    return _recorded(trace, view, lambda serializer: serializer.serialize())


def record_html(trace: Trace, view: View = "first-person") -> str:
    """The same recording inside viser's client, as one HTML document that plays offline (viser's `as_html`)."""
    return _recorded(trace, view, lambda serializer: serializer.as_html())


def _recorded(trace: Trace, view: View, finish: Callable[[StateSerializer], T]) -> T:
    if view not in VIEWS:
        raise ValueError(f"unknown view {view!r} (one of {', '.join(VIEWS)})")
    field = _field(trace)
    with _LOCK:
        # viser prints its address on start; a recording has no audience, so keep it quiet.
        with contextlib.redirect_stdout(io.StringIO()):
            server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
        try:
            return finish(_record_on(server, trace, field, view))
        finally:
            with contextlib.redirect_stdout(io.StringIO()):
                server.stop()


def _record_on(server: viser.ViserServer, trace: Trace, field: FieldConfig, view: View) -> StateSerializer:
    serializer = server.get_scene_serializer()
    camera = RecordedCamera(server)
    scene = ParticipantScene(server, field, camera=camera)
    avatar = _Avatar(server) if view == "top-down" else None
    if view == "top-down":
        camera.fov = math.radians(50.0)
        camera.position = (0.0, -0.75 * field.height, 0.9 * field.width)
        camera.look_at = (0.0, -0.05 * field.height, 0.0)
    t0 = trace.t[0]
    elapsed = 0.0
    for i in range(len(trace.t)):
        # Sleep to this row's logged time (never backwards: rows are sorted by tick).
        due = max(trace.t[i] - t0, elapsed)
        serializer.insert_sleep(due - elapsed)
        elapsed = due
        x, y, yaw = trace.px[i], trace.py[i], trace.pyaw[i]
        face = trace.pface[i] if trace.pface[i] is not None else yaw
        rx, ry, ryaw = trace.rx[i], trace.ry[i], trace.ryaw[i]
        with server.atomic():
            scene.set_target(_target(trace.target[i]))
            scene.set_robot(None if rx is None or ry is None or ryaw is None else Pose(rx, ry, ryaw))
            if avatar is not None:
                avatar.move(x, y, yaw, face)
            else:
                scene.set_camera(Pose(x, y, yaw), face - yaw)
    # Hold the last frame for one tick, so the recording's duration covers it.
    serializer.insert_sleep(0.05)
    return serializer
