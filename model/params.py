"""Parameters and configurations of the model, validated at the boundary.

Every field that would silently break the model (a state outside [-1, 1], NaN, a
negative speed, a grid resolution <= 0) is refused by pydantic with the field's name.
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

DT = 0.05
"""One tick of the model and the logger: 50 ms (20 Hz), as in the paper."""


class _Frozen(BaseModel):
    # allow_inf_nan=False turns NaN/inf into a validation error naming the field.
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)


class State(_Frozen):
    """Internal state s = (c, a): control and acceptance, each in [-1, 1]."""

    c: float = Field(ge=-1.0, le=1.0, description="control: preference for involving oneself with the other")
    a: float = Field(ge=-1.0, le=1.0, description="acceptance: preference for being involved by the other")


class Behaviour(_Frozen):
    """Behavioural characteristics phi of an agent (docs/MODEL.md)."""

    max_speed: float = Field(0.8, gt=0, description="m/s")
    turn_rate: float = Field(math.pi / 2, gt=0, description="rad/s")
    personal_distance: float = Field(1.0, gt=0, description="r0 (m): kappa = 1 inside it")
    range: float = Field(2.0, gt=0, description="lambda (m): decay length of kappa beyond r0")
    min_distance: float = Field(0.6, ge=0, description="m: never closer to the other than this")
    speed_gain: float = Field(10.0, gt=0, description="k_v in v = v_max tanh(k_v |grad S|)")
    turn_gain: float = Field(20.0, gt=0, description="k_w in w = w_max tanh(k_w dS/dyaw)")
    onset_distance: float | None = Field(None, gt=0, description="m: kappa = 0 beyond it (the other is ignored); None: no cut-off")

    @model_validator(mode="after")
    def _min_inside_personal(self) -> Behaviour:
        if self.min_distance > self.personal_distance:
            raise ValueError("min_distance must not exceed personal_distance")
        if self.onset_distance is not None and self.onset_distance <= self.personal_distance:
            raise ValueError("onset_distance must exceed personal_distance")
        return self


PARTICIPANT_BEHAVIOUR = Behaviour(max_speed=1.2, personal_distance=1.0, range=1.25, onset_distance=3.6)
"""A walking person toward a standing robot (docs/MODEL.md, "Simulated participant").

Top speed and turn rate are the keyboard avatar's (1.2 m/s, 90 deg/s); clearance r0 =
1.0 m (pairs of walkers adapt only when their predicted distance falls below about 1 m);
lambda = 1.25 m (the obstacle term of a human steering model decays as exp(-0.8 d));
onset 3.6 m (the outer edge of Hall's social distance): nothing beyond it.
"""


class EstimatorConfig(_Frozen):
    """Grid search of the estimator h (docs/MODEL.md) and its variant (docs/MODEL.md)."""

    resolution: float = Field(0.05, gt=0, le=1.0, description="grid step over [-1, 1]^2")
    method: Literal["held", "window", "one-step"] = Field(
        "held",
        description="one-step: the paper's h on the last tick alone; window: L summed over recent ticks; "
        "held: squared errors summed over them, so on/off keys are matched by their mean",
    )
    window_s: float = Field(1.0, gt=0, le=10.0, description="s: decay time of the window's weights exp(-age / window_s)")

    @property
    def n_per_axis(self) -> int:
        return int(round(2.0 / self.resolution)) + 1


class PerceptionConfig(_Frozen):
    """How the simulated participant sees the robot (docs/MODEL.md, "Perception"; sources there).

    `literature`: the robot's place and heading carry a slowly varying error bounded by
    human judgments of a seen agent's distance, direction and facing; its motion is seen
    by the motion system: smoothed over the visual integration time, with a Weber
    fraction of error on the velocity. `ou`: the earlier judgment-call error (an
    Ornstein-Uhlenbeck offset on the pose, `perceive_*` of ParticipantConfig), kept for
    comparison. `exact`: the true pose.
    """

    model: Literal["literature", "ou", "exact"] = "literature"
    distance_weber: float = Field(0.05, ge=0, le=0.5, description="sd of the seen distance / distance")
    direction_sd_deg: float = Field(1.0, ge=0, le=20.0, description="sd of the seen direction to the robot")
    heading_sd_deg: float = Field(2.0, ge=0, le=45.0, description="sd of the seen facing of the robot")
    pose_tau: float = Field(0.3, gt=0, le=10.0, description="s: correlation time of those errors (a fixation)")
    speed_weber: float = Field(0.06, ge=0, le=0.5, description="sd of the seen velocity / speed (and of the turn rate)")
    integration_s: float = Field(0.1, gt=0, le=2.0, description="s: the motion system averages the motion over this time")
    field_of_view_deg: float | None = Field(90.0, gt=0, le=360.0, description="horizontal field of view; None: it always sees the robot")
    search_after_s: float = Field(0.5, ge=0, le=10.0, description="s unseen before it turns to look for a robot it may meet")


class ParticipantConfig(_Frozen):
    """A simulated participant driving the keyboard avatar (docs/MODEL.md).

    Rates are per second; the participant's g runs every 50 ms tick.
    """

    psi: float = Field(-0.01, gt=-1.0, lt=1.0, description="consideration per 50 ms tick; < 0 rejects")
    initial: State = Field(State(c=-0.3, a=-0.3), description="its own baseline toward the robot, also the start")
    baseline_rate: float = Field(0.2, gt=0, le=20.0, description="1/s: pull of its state back to the baseline")
    approach_state: State = State(c=0.5, a=0.5)
    behaviour: Behaviour = Field(default_factory=lambda: PARTICIPANT_BEHAVIOUR)
    observed: Behaviour = Field(default_factory=Behaviour, description="phi it assumes for the robot")
    estimator: EstimatorConfig = EstimatorConfig()
    goal_weight_pole: float = Field(1.0, ge=0)
    goal_weight_object: float = Field(1.0, ge=0)
    social_gain: float = Field(1.25, ge=0, description="m: K of the social term K c grad I (K = lambda: it stops at r0)")
    deadband_deg: float = Field(2.0, ge=0, le=45.0, description="heading errors below this are not corrected")
    walk_angle_deg: float = Field(30.0, gt=0, le=180.0, description="beyond this heading error it turns in place")
    hesitate: float = Field(0.3, ge=0, le=1.0, description="stops walking while |goal + social| < this x goal weight")
    perception: PerceptionConfig = Field(default_factory=lambda: PerceptionConfig())
    perceive_pos_sd: float = Field(0.10, ge=0, le=2.0, description="m: sd of its error in the robot's position (perception.model = ou)")
    perceive_yaw_sd_deg: float = Field(10.0, ge=0, le=90.0, description="sd of its error in the robot's yaw (ou)")
    perceive_tau: float = Field(0.5, gt=0, le=10.0, description="s: correlation time of those errors (ou)")
    sway_amplitude_deg: float = Field(
        0.0, ge=0, le=20.0, description="treadmill gait: amplitude of the body's yaw sway while walking (0: keyboard)"
    )
    sway_frequency_hz: float = Field(0.9, gt=0, le=3.0, description="treadmill gait: stride frequency of that sway")
    learning_rate: float = Field(0.0, ge=0, le=1.0, description="delta-rule rate of its belief how far the robot intrudes (0: no learning)")

    @field_validator("initial")
    @classmethod
    def _baseline_inside(cls, v: State) -> State:
        # Its g works on atanh(s): a baseline at +-1 would be infinitely far out.
        if abs(v.c) >= 1.0 or abs(v.a) >= 1.0:
            raise ValueError("a participant's baseline state must lie strictly inside (-1, 1)")
        return v


class Spread(_Frozen):
    """A normal distribution, clipped to [low, high] when drawn."""

    mean: float
    sd: float = Field(0.0, ge=0)
    low: float = -math.inf
    high: float = math.inf

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=True)

    @model_validator(mode="after")
    def _finite_centre(self) -> Spread:
        if not math.isfinite(self.mean) or not math.isfinite(self.sd):
            raise ValueError("mean and sd must be finite")
        if self.low > self.high:
            raise ValueError("low must not exceed high")
        return self


class PopulationConfig(_Frozen):
    """Distributions from which simulated participants are drawn, one per participant.

    Centres come from the literature or are judgment calls (docs/MODEL.md); the spreads
    of the clearance, the social gain and the deadband are calibrated on the still robot
    and the RW condition only (experiments/simulation/calibrate.py).
    """

    psi: Spread = Spread(mean=-0.01, sd=0.003, low=-0.05, high=0.0)
    c0: Spread = Spread(mean=-0.3, sd=0.15, low=-0.9, high=0.9)
    a0: Spread = Spread(mean=-0.3, sd=0.15, low=-0.9, high=0.9)
    goal_weight_pole: Spread = Spread(mean=1.0, sd=0.0, low=0.5, high=2.0)
    goal_weight_object: Spread = Spread(mean=1.0, sd=0.0, low=0.5, high=2.0)
    clearance: Spread = Spread(mean=1.0, sd=0.45, low=0.7, high=1.5)
    social_gain: Spread = Spread(mean=1.25, sd=0.9, low=0.3, high=3.0)
    deadband_deg: Spread = Spread(mean=2.0, sd=3.0, low=0.5, high=10.0)
    walk_angle_deg: Spread = Spread(mean=30.0, sd=0.0, low=10.0, high=90.0)
    # Treadmill locomotion only (drawn for everyone, so a participant is the same person
    # under either locomotion): the stride's transverse pelvis rotation, docs/MODEL.md.
    sway_amplitude_deg: Spread = Spread(mean=4.0, sd=1.5, low=1.0, high=8.0)
    sway_frequency_hz: Spread = Spread(mean=0.9, sd=0.08, low=0.6, high=1.2)


Point = tuple[float, float]

Locomotion = Literal["keyboard", "treadmill"]
"""How a simulated participant walks: the browser lab's keys, or a treadmill with a head-mounted display."""


class FieldConfig(_Frozen):
    """The field and protocol geometry of docs/PROTOCOL.md."""

    width: float = Field(16.0, gt=0)
    height: float = Field(12.0, gt=0)
    poles: dict[int, Point] = Field(
        default_factory=lambda: {
            0: (-7.0, -3.5),
            1: (-7.0, 0.0),
            2: (-7.0, 3.5),
            3: (7.0, -3.5),
            4: (7.0, 0.0),
            5: (7.0, 3.5),
        }
    )
    home: Point = (0.0, 0.0)
    start: tuple[float, float, float] = Field((-6.4, 0.0, 0.0), description="x, y, yaw beside pole 1 facing +x")
    reach_pole: float = Field(0.6, gt=0)
    reach_object: float = Field(1.0, gt=0)
    stop_robot: float = Field(0.5, ge=0, description="the participant is stopped this far from the robot")
    stop_pole: float = Field(0.3, ge=0, description="and this far from a pole")
    wall_margin: float = Field(0.25, ge=0, description="body radius kept from the walls")
    object_offset: float = Field(0.35, ge=0, description="object held this far in front of the robot")
    walk_speed: float = Field(1.2, gt=0, description="participant forward speed, m/s")
    back_speed: float = Field(0.6, gt=0, description="participant backward speed, m/s")
    turn_speed: float = Field(math.pi / 2, gt=0, description="participant turning, rad/s")

    @model_validator(mode="after")
    def _inside(self) -> FieldConfig:
        hx, hy = self.width / 2, self.height / 2
        for name, (x, y) in [("home", self.home), ("start", self.start[:2])] + [(f"pole {k}", p) for k, p in self.poles.items()]:
            if not (-hx < x < hx and -hy < y < hy):
                raise ValueError(f"{name} at ({x}, {y}) lies outside the field")
        left = [k for k, (x, _) in self.poles.items() if x < 0]
        right = [k for k, (x, _) in self.poles.items() if x > 0]
        if not left or not right:
            raise ValueError("poles are needed on both sides of the field (x < 0 and x > 0)")
        return self

    def side(self, k: int) -> int:
        """-1 for a pole on the left (x < 0), +1 on the right."""
        return -1 if self.poles[k][0] < 0 else 1
