"""What goes over the wire: the participant page's websocket messages, close codes, the monitor.

The page (static/participant.js) sends the client messages below on `/p/<token>/ws`; the
server answers with screens, progress, view and error messages (`app.live.screens`)
and closes with a `CloseCode` when the page must not reconnect. The page learns the
close codes from the server (`app.web.viser_page`), not from a copy.
"""

from __future__ import annotations

import math
from enum import IntEnum
from typing import Annotated, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, TypeAdapter

from app.schemas import PreflightResult
from app.text import refused_character


class CloseCode(IntEnum):
    """Key websocket close codes after which the page stays closed."""

    TAKEN_OVER = 4001  # a newer tab has the experiment
    REFUSED = 4002  # another tab has it and second_tab = "refuse"
    FORGOTTEN = 4003  # the participant was withdrawn
    FLOOD = 4004  # over its message budget for a second (our page never is: it stays closed)
    BAD_REPORT = 4005  # reported drawing poses the kinematics cannot reach (a broken or hostile page)


#: Closing before the handshake completes: the browser sees HTTP 403.
CLOSE_POLICY = 1008


# --- messages from the participant page ------------------------------------------------


class _Wire(BaseModel):
    """A message our own page sends: JSON types exactly (no "true" for true, no "1" for 1)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)


class KeysMessage(_Wire):
    """The set of held movement keys after a change, with the browser's event time."""

    type: Literal["keys"]
    keys: str = Field(max_length=8, pattern=r"^[WASD]*$")
    t: float = Field(ge=0, description="event time, ms on the page's clock")
    now: float = Field(ge=0, description="send time, ms on the page's clock")
    seq: int = Field(0, ge=0, le=2**53, description="the page's count of its input changes (the state stream acknowledges it)")


class FaceMessage(_Wire):
    """Mouse-look: the face yaw relative to the body, radians, +/- pi/2."""

    type: Literal["face"]
    yaw: float = Field(ge=-math.pi / 2, le=math.pi / 2)


class StickMessage(_Wire):
    """An analog stick (gamepad, treadmill, headset controller) after a change, with its event time."""

    type: Literal["stick"]
    fwd: float = Field(ge=-1, le=1, description="forward, as a fraction of the walking speed (back: of the backward speed)")
    turn: float = Field(ge=-1, le=1, description="turning, as a fraction of the turning speed, positive to the left")
    t: float = Field(ge=0, description="event time, ms on the page's clock")
    now: float = Field(ge=0, description="send time, ms on the page's clock")
    seq: int = Field(0, ge=0, le=2**53, description="the page's count of its input changes")


class ClockMessage(_Wire):
    """The page's answer to the server's clock probe: the probe's server time, and the page's own."""

    type: Literal["clock"]
    server: float = Field(ge=0, description="the probe's server time, ms, echoed")
    now: float = Field(ge=0, description="the page's clock when it answered, ms")


_Finite = Annotated[float, Field(ge=-1e6, le=1e6)]


class DrawnReport(_Wire):
    """What the page drew at a tick's time: the participant (x, y, body yaw, face yaw in the
    world), the robot (x, y, yaw) and, in VR, the head (x, y, z, qw, qx, qy, qz)."""

    seg: int = Field(ge=0, description="the state stream's segment the tick belongs to")
    tick: int = Field(ge=0)
    pose: tuple[_Finite, _Finite, _Finite, _Finite]
    robot: tuple[_Finite, _Finite, _Finite] | None = None
    head: tuple[_Finite, _Finite, _Finite, _Finite, _Finite, _Finite, _Finite] | None = None
    age: float = Field(0.0, ge=0, le=60, description="s since the frame on screen at the tick's time was drawn")


#: The page sends its reports together, up to this many ticks' or this long after the first
#: of them was ready: each message costs the server's loop far more than its contents
#: (a wake-up, the websocket's parsing, the validation), and the rows wait `drawn_wait` anyway.
DRAWN_BATCH = 4
DRAWN_BATCH_S = 0.1


class DrawnMessage(_Wire):
    """The page's reports of what it drew, one per tick, oldest first."""

    type: Literal["drawn"]
    reports: list[DrawnReport] = Field(min_length=1, max_length=2 * DRAWN_BATCH)


class FocusMessage(_Wire):
    type: Literal["focus"]
    focused: bool


class StartMessage(_Wire):
    """Enter or the Start button: begin (or continue after a pause) the current phase."""

    type: Literal["start"]


class PingMessage(_Wire):
    type: Literal["ping"]
    now: float = Field(ge=0)


def _page_text(v: str) -> str:
    # What a browser reports (renderer, user agent) goes into trials.csv: the text rule of
    # app/text.py, and no leading formula character (no browser's string starts with one).
    why = refused_character(v) or ("starts with a formula character" if v[:1] in ("=", "+", "-", "@", "|") else None)
    if why:
        raise ValueError(why)
    return v


PageText = Annotated[str, AfterValidator(_page_text)]


class PreflightMessage(_Wire):
    """The preflight check's measurements (static/participant.js `runPreflight`)."""

    type: Literal["preflight"]
    webgl: bool
    width: int = Field(ge=0, le=100_000, description="window inner size, CSS pixels")
    height: int = Field(ge=0, le=100_000)
    keyboard: bool = Field(description="the page received the Enter key that started the check")
    fps: float = Field(ge=0, le=10_000, description="animation frames per second over ~3 s in the field scene")
    renderer: PageText = Field("", max_length=200)

    def result(self) -> PreflightResult:
        return PreflightResult.model_validate(self.model_dump(exclude={"type"}))


class TelemetryMessage(_Wire):
    """What the page measured so far in one phase (sent every few seconds and when it ends)."""

    type: Literal["telemetry"]
    phase: Literal["familiarization", "practice", "trial"]
    trial: int = Field(ge=0, le=3)
    fps_p5: float | None = Field(None, ge=0, le=10_000)
    fps_p50: float | None = Field(None, ge=0, le=10_000)
    webgl_renderer: PageText = Field("", max_length=200)
    user_agent: PageText = Field("", max_length=400)
    device_pixel_ratio: float = Field(ge=0, le=20)
    window_width: int = Field(ge=0, le=100_000)
    window_height: int = Field(ge=0, le=100_000)
    pointer_lock_share: float = Field(ge=0, le=1)
    focus_share: float = Field(ge=0, le=1)

    def values(self) -> tuple[str, int, dict[str, object]]:
        return self.phase, self.trial, self.model_dump(exclude={"type", "phase", "trial"})


ClientMessage = Annotated[
    KeysMessage
    | StickMessage
    | FaceMessage
    | FocusMessage
    | StartMessage
    | PingMessage
    | ClockMessage
    | DrawnMessage
    | PreflightMessage
    | TelemetryMessage,
    Field(discriminator="type"),
]
CLIENT_MESSAGE: TypeAdapter[ClientMessage] = TypeAdapter(ClientMessage)


# --- the live monitor -------------------------------------------------------------------


class PoseOut(BaseModel):
    x: float
    y: float
    yaw: float


class StatePoint(BaseModel):
    """The robot's state and estimate at active time t (s) of the running phase."""

    t: float
    c: float
    a: float
    est_c: float
    est_a: float


class LiveSnapshot(BaseModel):
    """What the experimenter's monitor shows of one participant (polled, ~2-10 Hz)."""

    participant_id: str
    phase: str | None = Field(description="familiarization, practice, trial, questionnaire, end, or None before start")
    trial: int = Field(description="1..3 in a trial or its questionnaire, else 0")
    task: int = Field(description="1-based current task, 0 outside a phase")
    n_tasks: int
    target: str | None
    target_xy: tuple[float, float] | None
    participant: PoseOut | None
    face_yaw: float | None = Field(description="world-frame face yaw (p_face_yaw)")
    robot: PoseOut | None
    participant_trail: list[tuple[float, float]] = Field(description="last ~60 s, one point per tick")
    robot_trail: list[tuple[float, float]]
    state_history: list[StatePoint] = Field(description="model robot only; last ~60 s")
    tick: int
    condition: str | None = Field(None, description="the trial's robot: RW or psi=<n>:c0=<n>:a0=<n>; None outside trials")
    psi: float | None = None
    c0: float | None = Field(None, description="the model robot's initial c")
    a0: float | None = Field(None, description="the model robot's initial a")
    connected: bool = Field(description="the participant's experiment page is open")
    status: str = Field(description="instructions, running, paused, questionnaire, end; offline: the page is closed mid-phase")
    malformed_messages: int = 0
    tick_late_ms_p99: float | None = None
    missed_ticks: int = 0
    view_frames: int = Field(0, description="state messages (robot, target, logged pose) streamed to the participant's page so far")
    sent_at_once: int = Field(0, description="messages written to the page's socket at once, without a task (not those that waited for it)")
    states_dropped: int = Field(0, description="tick states not sent to a page that stopped reading (the next one supersedes each)")
