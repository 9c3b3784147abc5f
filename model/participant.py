"""The simulated participant: the model plus a goal term, driving the server's keyboard avatar.

Each 50 ms tick it (docs/MODEL.md, "Simulated participant"):

1. perceives the robot as a person does (model/perception.py): a slowly varying error of
   its place and facing, its motion smoothed with a Weber fraction of error, and only
   inside its field of view; outside it, it remembers where it last saw the robot and
   looks round for it (the page's mouse-look: the view turns, the body walks on) when
   it may walk into it;
2. estimates the robot's state from that with h and adapts its own by g, with a pull back
   to its own baseline (model/update.py, `consider_bounded`);
3. wants to go along `w unit(target - p) + K c grad I(r, theta_robot->me)`: the goal plus
   f's control term toward the robot, with a person's clearance and avoidance range;
   within the onset distance it then takes the heading nearest that direction whose
   predicted passing distance from the robot (at the robot's seen velocity) is at least
   its clearance: people adapt their path only when the predicted minimal distance is
   below about 1 m, and only to raise it (docs/MODEL.md);
4. presses keys for it as the avatar allows: W (1.2 m/s) or nothing, A/D (90 deg/s) or
   nothing; it turns in place when the heading is far off, leaves small heading errors
   alone, and stops while the robot's push cancels the goal;
5. moves exactly as the server integrates held keys (model/field.py `move_avatar`, two
   25 ms sub-steps, walls, poles and the robot blocking); on a treadmill its body's yaw
   also sways with its stride while it walks (`sway_amplitude_deg`);
6. learns, if `learning_rate` > 0: after each pole task a delta-rule belief of how far
   the robot came inside its clearance widens its clearance and onset distance.
"""

from __future__ import annotations

import math

import numpy as np

from model.behaviour import social_gradient
from model.estimation import Estimator
from model.field import block, move_avatar
from model.geometry import Pose, keep_distance, wrap
from model.params import DT, Behaviour, FieldConfig, ParticipantConfig
from model.perception import Perception
from model.update import consider_bounded

XY = tuple[float, float]
# Headings tried around the wanted one, nearest first: 0, +-2.5 deg, ... +-180 deg.
_OFFSETS = np.radians(np.concatenate([[0.0], np.repeat(np.arange(2.5, 180.1, 2.5), 2) * np.tile([1.0, -1.0], 72)]))
# The same, one side first (+2.5 ... +180 deg), then the other.
_ONE_SIDE = np.radians(np.concatenate([[0.0], np.arange(2.5, 180.1, 2.5), -np.arange(2.5, 180.1, 2.5)]))
SUBSTEPS = 2  # the server integrates held keys in sub-steps of at most 25 ms (app/flow/avatar.py)


class SimulatedParticipant:
    """Walks to its target with the keyboard while reacting to the robot."""

    def __init__(self, cfg: ParticipantConfig, pose: Pose, rng: np.random.Generator):
        self.cfg = cfg
        self.rng = rng
        self.estimator = Estimator(cfg.estimator, cfg.observed)
        self.pose = pose
        self.baseline: tuple[float, float] = (cfg.initial.c, cfg.initial.a)
        self.state: tuple[float, float] = self.baseline
        self.keys = ""  # held keys of the last tick, as the export logs them
        self.perception = Perception(cfg, rng)
        self.behaviour: Behaviour = cfg.behaviour  # widened by learning
        self.belief = 0.0  # m: how far it expects the robot to come inside its clearance
        self.searching = False  # looking round for the robot this tick
        self._gaze = 0.0  # rad: where it looks, relative to where it steers (mouse-look)
        self._pull = cfg.baseline_rate * DT
        self._sway = 0.0  # rad: the stride's yaw offset of the body from where it steers
        self._stride = 0.0  # rad: phase of the stride, advancing while it walks
        self._closest = math.inf  # m: closest the robot came in this pole task
        self._side = 0.0  # the side it passes the robot on: +1 left, -1 right, 0 not chosen
        self._pole_task = False
        #: per tick it updated its h, (me, robot before, robot after) true and as seen: the
        #: perception check (experiments/simulation/perception.py) reads it; None records nothing.
        self.observations: list[tuple[Pose, Pose, Pose, Pose, Pose]] | None = None
        #: per tick with a robot, (me, where it looks, robot before, robot after, object task),
        #: and None at each task start: what its perception was given, so that the perception
        #: check can replay other perceptions on the same ticks; None records nothing.
        self.views: list[tuple[Pose, float, Pose, Pose, bool] | None] | None = None

    @property
    def est(self) -> tuple[float, float]:
        return self.estimator.est

    def social_state(self, object_task: bool) -> tuple[float, float]:
        # Toward the object it wants the robot; afterwards its running state is back.
        s = self.cfg.approach_state
        return (s.c, s.a) if object_task else self.state

    @property
    def steer_yaw(self) -> float:
        """Where it steers: its body's yaw without the stride's sway."""
        return wrap(self.pose.yaw - self._sway)

    @property
    def view_yaw(self) -> float:
        """Where it looks: where it steers, turned by its gaze (a head-mounted display does not sway with the pelvis)."""
        return wrap(self.steer_yaw + self._gaze)

    def new_task(self) -> None:
        """A task starts: the robot jumped home, so its last seen pose is no longer a move."""
        self.perception.new_task()
        if self.views is not None:
            self.views.append(None)
        rate = self.cfg.learning_rate
        if rate > 0.0 and self._pole_task and math.isfinite(self._closest):
            # Rescorla-Wagner's delta rule on how far the robot came inside its clearance.
            base = self.cfg.behaviour
            intrusion = max(0.0, base.personal_distance - self._closest)
            self.belief += rate * (intrusion - self.belief)
            scale = 1.0 + self.belief / base.personal_distance
            onset = base.onset_distance * scale if base.onset_distance is not None else None
            self.behaviour = base.model_copy(update={"personal_distance": base.personal_distance * scale, "onset_distance": onset})
        self._closest = math.inf
        self._side = 0.0

    def want(self, target: XY, object_task: bool, robot: Pose | None) -> tuple[float, float, float]:
        """The direction it wants to walk (x, y) and the goal weight it is measured against."""
        cfg = self.cfg
        p = self.pose
        w = cfg.goal_weight_object if object_task else cfg.goal_weight_pole
        tx, ty = target[0] - p.x, target[1] - p.y
        dist = math.hypot(tx, ty)
        vx, vy = (w * tx / dist, w * ty / dist) if dist > 1e-9 else (0.0, 0.0)
        if robot is not None:
            c, _ = self.social_state(object_task)
            g = social_gradient(p, robot, self.behaviour)
            # f's control term, unsaturated: K c grad I, so the push grows smoothly as the
            # robot comes near and K sets where it matches the goal.
            gr, gt = cfg.social_gain * c * g.g1r, cfg.social_gain * c * g.g1t
            vx += gr * g.ux - gt * g.uy
            vy += gr * g.uy + gt * g.ux
        return vx, vy, w

    def step(
        self,
        target: XY,
        object_task: bool,
        robot_before: Pose | None,
        robot_after: Pose | None,
        field: FieldConfig,
    ) -> Pose:
        cfg = self.cfg
        me = self.pose
        robot = None  # where it believes the robot is: seen now, or remembered
        if robot_after is not None:
            self._pole_task = not object_task
            self._closest = min(self._closest, math.hypot(robot_after.x - me.x, robot_after.y - me.y))
            if self.views is not None:
                self.views.append((me, self.view_yaw, robot_before or robot_after, robot_after, object_task))
            seen = self.perception.see(self.view_yaw, me, robot_before or robot_after, robot_after)
            if seen is not None:
                if self.observations is not None:
                    self.observations.append((me, robot_before or robot_after, robot_after, *seen))
                if cfg.psi != 0.0:
                    self.estimator.update(me, *seen)
                    if not object_task:
                        self.state = consider_bounded(self.state, self.est, cfg.psi, self.baseline, self._pull)
            elif cfg.psi != 0.0 and not object_task and self.perception.unseen_s > 0.0:
                # Out of sight: nothing to consider, its state relaxes toward its baseline.
                self.state = consider_bounded(self.state, self.est, 0.0, self.baseline, self._pull)
            robot = self._look(self.perception.memory)
        vx, vy, w = self.want(target, object_task, robot)
        if robot is not None and not object_task:
            vx, vy = self._keep_clear(vx, vy, robot, field.walk_speed, field)
        look = self._search(vx, vy, robot)
        # It looks round at the avatar's turn rate (judgment) and back ahead when not searching.
        aim = wrap(look - self.steer_yaw) if look is not None else 0.0
        step = field.turn_speed * DT
        self._gaze = wrap(self._gaze + max(-step, min(step, wrap(aim - self._gaze))))
        fwd, turn = self._keys(vx, vy, w, field)
        pose = self.pose
        robot_xy = (robot_after.x, robot_after.y) if robot_after is not None else None
        h = DT / SUBSTEPS
        for _ in range(SUBSTEPS):
            pose = move_avatar(pose, fwd * h, turn * h, field, robot_xy)
        if robot_xy is not None:
            x, y = keep_distance((me.x, me.y), (pose.x, pose.y), robot_xy, self.behaviour.min_distance)
            x, y = block((me.x, me.y), (x, y), field, robot_xy)
            pose = Pose(x, y, pose.yaw)
        if fwd > 0.0 and cfg.sway_amplitude_deg > 0.0:
            # The stride's yaw sway of the tracked body, on top of where it steers.
            self._stride += 2.0 * math.pi * cfg.sway_frequency_hz * DT
            sway = math.radians(cfg.sway_amplitude_deg) * math.sin(self._stride)
            pose = Pose(pose.x, pose.y, wrap(pose.yaw + sway - self._sway))
            self._sway = sway
        self.pose = pose
        return pose

    def _look(self, memory: Pose | None) -> Pose | None:
        """The remembered robot, unless it looks at that place and the robot is not there."""
        fov = self.cfg.perception.field_of_view_deg
        if memory is None or fov is None or self.perception.unseen_s == 0.0:
            return memory
        bearing = math.atan2(memory.y - self.pose.y, memory.x - self.pose.x)
        # Well inside the view (15 deg from its edge; judgment): it would see the robot there.
        if abs(wrap(bearing - self.view_yaw)) <= math.radians(fov / 2 - 15.0):
            self.perception.forget()
            return None
        return memory

    def _search(self, vx: float, vy: float, robot: Pose | None) -> float | None:
        """The direction to look in, if it looks for a robot it may walk into; else None."""
        self.searching = False
        p = self.cfg.perception
        if robot is None or p.field_of_view_deg is None or self.perception.unseen_s < p.search_after_s:
            return None
        if math.hypot(vx, vy) < 1e-9:
            return None
        rx, ry = robot.x - self.pose.x, robot.y - self.pose.y
        onset = self.behaviour.onset_distance if self.behaviour.onset_distance is not None else math.inf
        bearing = math.atan2(ry, rx)
        # Only a robot it remembers near and on the side it walks to can be in its way.
        if math.hypot(rx, ry) >= onset or abs(wrap(bearing - math.atan2(vy, vx))) > math.pi / 2:
            return None
        self.searching = True
        return bearing

    def _keep_clear(self, vx: float, vy: float, robot: Pose, speed: float, field: FieldConfig) -> tuple[float, float]:
        """The heading nearest (vx, vy) whose predicted passing distance is >= the clearance."""
        b = self.behaviour
        rx, ry = robot.x - self.pose.x, robot.y - self.pose.y
        r = math.hypot(rx, ry)
        onset = b.onset_distance if b.onset_distance is not None else math.inf
        want = math.hypot(vx, vy)
        if r >= onset or want < 1e-9:
            self._side = 0.0
            return vx, vy
        heading = math.atan2(vy, vx)
        # Once it has chosen a side to pass the robot on, it keeps it while any heading on
        # that side clears (walkers preserve the order of passing they chose; without this
        # a robot straight ahead makes it dither between left and right).
        offsets = _OFFSETS if self._side == 0.0 else _ONE_SIDE * self._side
        phi = heading + offsets
        # Relative motion of the robot seen from me if I walk along phi at full speed.
        v = self.perception.velocity
        wx = v[0] - speed * np.cos(phi)
        wy = v[1] - speed * np.sin(phi)
        w2 = np.maximum(wx * wx + wy * wy, 1e-12)
        t = np.maximum(-(rx * wx + ry * wy) / w2, 0.0)  # time of closest approach, if ahead
        mpd = np.hypot(rx + wx * t, ry + wy * t)
        # A heading that walks into a wall within a second does not pass anything.
        hx, hy = field.width / 2 - field.wall_margin, field.height / 2 - field.wall_margin
        ax, ay = self.pose.x + speed * np.cos(phi), self.pose.y + speed * np.sin(phi)
        inside = (np.abs(ax) < hx) & (np.abs(ay) < hy)
        mpd = np.where(inside, mpd, 0.0)
        ok = mpd >= b.personal_distance
        if ok[0]:
            return vx, vy
        k = int(np.argmax(ok)) if ok.any() else int(np.argmax(mpd))
        if offsets[k] != 0.0:
            self._side = 1.0 if offsets[k] > 0 else -1.0
        return want * math.cos(phi[k]), want * math.sin(phi[k])

    def _keys(self, vx: float, vy: float, w: float, field: FieldConfig) -> tuple[float, float]:
        """(forward m/s, turn rad/s) of the keys it holds this tick, and `keys` as logged."""
        cfg = self.cfg
        want = math.hypot(vx, vy)
        if want < 1e-9:
            self.keys = ""
            return 0.0, 0.0
        err = wrap(math.atan2(vy, vx) - self.steer_yaw)
        turn = 0.0
        keys = ""
        if abs(err) > math.radians(cfg.deadband_deg):
            # A key held for part of the tick: it stops turning once it faces where it wants.
            turn = math.copysign(min(field.turn_speed, abs(err) / DT), err)
            keys = "A" if err > 0 else "D"
        walking = abs(err) < math.radians(cfg.walk_angle_deg) and want >= cfg.hesitate * w
        if walking:
            keys = "W" + keys
        self.keys = keys
        return (field.walk_speed if walking else 0.0), turn
