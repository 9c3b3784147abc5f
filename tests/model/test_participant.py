"""The simulated participant: the keyboard avatar's kinematics and a bounded rejection."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from model.agents import ModelRobot, SimulatedParticipant
from model.behaviour import social_gradient
from model.field import move_avatar
from model.geometry import Pose
from model.params import PARTICIPANT_BEHAVIOUR, FieldConfig, ParticipantConfig, PerceptionConfig, State
from model.perception import Perception
from model.protocol import trial_targets
from model.robots import ModelRobotConfig
from model.simulation import run_phase
from model.tasks.object import object_position
from model.trial import PhaseRun
from model.update import consider_bounded

FIELD = FieldConfig()
#: The true pose, all round: for tests of what it does with what it sees.
EXACT = PerceptionConfig(model="exact", field_of_view_deg=None)


@settings(deadline=None, max_examples=200)
@given(
    c=st.floats(-0.9, 0.9),
    a=st.floats(-0.9, 0.9),
    psi=st.floats(-0.05, 0.0),
    rate=st.floats(0.05, 1.0),
    other=st.tuples(st.floats(-1, 1), st.floats(-1, 1)),
)
def test_rejection_stays_strictly_inside_and_within_its_bound(c: float, a: float, psi: float, rate: float, other) -> None:
    pull = rate * 0.05
    s = (c, a)
    u_max = 2 * abs(psi) / pull
    for _ in range(2000):  # bounded: 100 s of the most rejecting input
        s = consider_bounded(s, other, psi, (c, a), pull)
    for v, base in zip(s, (c, a)):
        assert -1.0 < v < 1.0
        assert abs(math.atanh(v) - math.atanh(base)) <= u_max + 1e-9


def test_rejection_responds_by_degree() -> None:
    """A more approaching robot (higher c_hat, a_hat) pushes the state further from baseline."""
    ends = []
    for other in [0.0, 0.5, 1.0]:
        s = (-0.3, -0.3)
        for _ in range(600):
            s = consider_bounded(s, (other, other), -0.01, (-0.3, -0.3), 0.01)
        ends.append(s[0])
    assert ends[0] > ends[1] > ends[2] > -1.0


def test_it_moves_as_the_keyboard_avatar_does() -> None:
    rng = np.random.default_rng(3)
    person = SimulatedParticipant(ParticipantConfig(), Pose(*FIELD.start), rng)
    robot = ModelRobot(ModelRobotConfig(psi=0.001), Pose(0.0, 0.0, math.pi))
    res = run_phase(PhaseRun(trial_targets(3, FIELD), FIELD, robot, person.pose), person)
    p = np.array([[r.participant.x, r.participant.y, r.participant.yaw] for r in res.records])
    step = np.hypot(np.diff(p[:, 0]), np.diff(p[:, 1]))
    turn = np.abs((np.diff(p[:, 2]) + math.pi) % (2 * math.pi) - math.pi)
    # Sliding around the robot at its minimum distance may lengthen a step by a hair (< 0.1 %).
    assert step.max() <= FIELD.walk_speed * 0.05 * 1.001
    assert turn.max() <= FIELD.turn_speed * 0.05 + 1e-9
    assert set(res.keys) <= {"", "W", "WA", "WD", "A", "D"}
    # Walking is all or nothing: a tick with W held and no obstacle moves a full step.
    assert np.mean(step[np.array([("W" in k) for k in res.keys[1:]])] > 0.9 * FIELD.walk_speed * 0.05) > 0.8
    states = np.array(res.participant_states)
    assert np.all(np.abs(states) < 1.0)


def test_it_rarely_gets_stuck() -> None:
    """A model robot can corner it against a wall (docs/MODEL.md): then the task times out and is
    skipped, as an experimenter would. Over 8 trials of drawn participants that stays rare."""
    from model.params import PopulationConfig
    from model.simulation import draw_participant

    tasks = stuck = 0
    for seed in range(8):
        cfg = draw_participant(PopulationConfig(), np.random.default_rng(seed))
        person = SimulatedParticipant(cfg, Pose(*FIELD.start), np.random.default_rng(100 + seed))
        robot = ModelRobot(ModelRobotConfig(psi=(0.001, 0.005, 0.01)[seed % 3]), Pose(0.0, 0.0, math.pi))
        res = run_phase(PhaseRun(trial_targets(seed, FIELD), FIELD, robot, person.pose), person)
        tasks, stuck = tasks + 10, stuck + res.timed_out_tasks
    assert stuck <= 0.05 * tasks


def test_a_participant_that_does_not_adapt_keeps_its_state() -> None:
    rng = np.random.default_rng(1)
    person = SimulatedParticipant(ParticipantConfig(psi=0.0, initial=State(c=-0.8, a=-0.8)), Pose(*FIELD.start), rng)
    robot = ModelRobot(ModelRobotConfig(psi=0.001), Pose(0.0, 0.0, math.pi))
    res = run_phase(PhaseRun(["pole:4", "pole:1"], FIELD, robot, person.pose), person)
    assert set(res.participant_states) == {(-0.8, -0.8)}


def _still_person(at: Pose = Pose(0.0, 0.0, 0.0), **cfg: object) -> SimulatedParticipant:
    return SimulatedParticipant(ParticipantConfig(**cfg), at, np.random.default_rng(0))


def test_its_wish_is_the_goal_weighted_for_the_task_plus_fs_control_term_toward_the_robot() -> None:
    """want(): w unit(target - p) + K c grad I(r, theta_robot->me) (docs/MODEL.md), w the goal
    weight of the task's kind and c its running state for a pole, its approach state for the object."""
    person = _still_person(goal_weight_pole=1.3, goal_weight_object=0.7, social_gain=2.0, initial=State(c=-0.6, a=0.2))
    target = (3.0, 4.0)  # 5 m away along (0.6, 0.8)
    for object_task, w in ((False, 1.3), (True, 0.7)):
        vx, vy, got_w = person.want(target, object_task, None)
        assert got_w == w and (vx, vy) == pytest.approx((0.6 * w, 0.8 * w), rel=1e-12)
    assert person.social_state(True) == (person.cfg.approach_state.c, person.cfg.approach_state.a)
    assert person.social_state(False) == (-0.6, 0.2)
    robot = Pose(1.2, -0.9, 2.0)
    g = social_gradient(person.pose, robot, person.cfg.behaviour)
    assert min(abs(g.g1r), abs(g.g1t), abs(g.ux), abs(g.uy)) > 1e-3  # every term counts here
    for object_task, w in ((False, 1.3), (True, 0.7)):
        c = person.social_state(object_task)[0]
        gr, gt = 2.0 * c * g.g1r, 2.0 * c * g.g1t
        vx, vy, _ = person.want(target, object_task, robot)
        assert (vx, vy) == pytest.approx((0.6 * w + gr * g.ux - gt * g.uy, 0.8 * w + gr * g.uy + gt * g.ux), rel=1e-12)
    # At its target the goal term is 0 (no direction, no NaN).
    assert person.want((0.0, 0.0), False, None) == (0.0, 0.0, 1.3)


def test_its_ou_perception_error_is_independent_per_axis_with_the_configured_sd_and_correlation_time() -> None:
    """The `ou` perception (the earlier judgment call, kept for comparison): an Ornstein-Uhlenbeck error on the robot's x, y and yaw: each with its own sd, independent
    of the others, its lag-one autocorrelation exp(-DT / tau)."""
    cfg = ParticipantConfig(
        perceive_pos_sd=0.1, perceive_yaw_sd_deg=10.0, perceive_tau=0.5, perception=PerceptionConfig(model="ou", field_of_view_deg=None)
    )
    eyes = Perception(cfg, np.random.default_rng(4))
    robot, me = Pose(2.0, 1.0, 0.5), Pose(0.0, 0.0, 0.0)

    def seen() -> Pose:
        eyes.see(0.0, me, robot, robot)
        assert eyes.memory is not None
        return eyes.memory

    errs = np.array([[s.x - robot.x, s.y - robot.y, s.yaw - robot.yaw] for s in (seen() for _ in range(40_000))])[200:]
    # 40,000 ticks of a process with correlation time 10 ticks: about 2,000 independent draws.
    assert errs.std(axis=0) == pytest.approx([0.1, 0.1, math.radians(10.0)], rel=0.08)
    corr = np.corrcoef(errs.T)
    assert np.all(np.abs(corr[np.triu_indices(3, 1)]) < 0.1)
    lag1 = [np.corrcoef(errs[:-1, i], errs[1:, i])[0, 1] for i in range(3)]
    assert lag1 == pytest.approx([math.exp(-0.05 / 0.5)] * 3, abs=0.02)


def test_it_sees_the_robots_velocity_smoothed_over_tau_from_zero_at_each_task() -> None:
    """With the exact (and the ou) perception, the robot's velocity as it sees it (used to predict the passing distance): an exponential
    average with time constant tau of the seen per-tick velocity, restarted from 0 at a new task."""
    person = _still_person(perception=EXACT, perceive_tau=0.5, psi=0.0)
    k = math.exp(-0.05 / 0.5)
    v = (0.6, -0.4)
    for _ in range(2):
        person.new_task()
        robot = Pose(4.0, 2.0, 0.0)
        for n in range(1, 60):
            moved = Pose(robot.x + v[0] * 0.05, robot.y + v[1] * 0.05, 0.0)
            person.step((-6.0, 0.0), False, robot, moved, FIELD)
            robot = moved
            share = 1.0 - k ** (n - 1)  # the first tick of a task sees no move yet
            assert person.perception.velocity == pytest.approx((v[0] * share, v[1] * share), rel=1e-9, abs=1e-12)


def test_it_adapts_its_state_by_g_in_pole_tasks_only() -> None:
    """With psi != 0 its running state moves (g, with its pull to the baseline) while it walks to a
    pole near the robot; toward the object it acts on its approach state and g does not run."""
    for object_task in (False, True):
        person = SimulatedParticipant(ParticipantConfig(psi=-0.05, perception=EXACT), Pose(-3.0, 0.0, 0.0), np.random.default_rng(2))
        robot = Pose(-1.0, 0.3, math.pi)
        for _ in range(40):
            moved = Pose(robot.x - 0.02, robot.y, math.pi)
            person.step((3.0, 0.0), object_task, robot, moved, FIELD)
            robot = moved
        changed = person.state != person.baseline
        assert changed is (not object_task)


def test_it_walks_a_pole_task_with_no_robot_in_the_field() -> None:
    person = SimulatedParticipant(ParticipantConfig(), Pose(*FIELD.start), np.random.default_rng(6))
    res = run_phase(PhaseRun(["pole:4", "pole:1"], FIELD, None, person.pose), person)
    assert [r.task for r in res.records if "reached" in r.events] == [1, 2]


def test_the_robot_stops_the_avatar_at_the_larger_of_the_fields_stop_distance_and_its_own_minimum() -> None:
    """Walking to a target just behind a still robot: the server's avatar is stopped at the field's
    stop_robot (0.5 m) from it, and the participant's own step at its minimum distance, which
    holds even when it misjudges where the robot is (a large perception error)."""
    robot = Pose(0.0, 0.02, math.pi)
    for min_distance, pos_sd, seeds in ((0.0, 0.0, [0]), (0.6, 1.0, [0, 1, 2, 3])):
        b = PARTICIPANT_BEHAVIOUR.model_copy(update={"personal_distance": max(min_distance, 0.05), "min_distance": min_distance})
        cfg = ParticipantConfig(psi=0.0, social_gain=0.0, perceive_pos_sd=pos_sd, perceive_yaw_sd_deg=0.0, behaviour=b,
                                perception=PerceptionConfig(model="ou", field_of_view_deg=None))  # fmt: skip
        limit = max(FIELD.stop_robot, min_distance)
        for seed in seeds:
            person = SimulatedParticipant(cfg, Pose(-2.0, 0.0, 0.0), np.random.default_rng(seed))
            d = [
                math.hypot(p.x - robot.x, p.y - robot.y) for p in (person.step((3.0, 0.0), False, robot, robot, FIELD) for _ in range(150))
            ]
            assert min(d) >= limit - 1e-9
            assert min(d) < limit + 1e-6  # it did press against that limit
            assert person.pose.x > 2.0  # and got round the robot


def _passing_distance(rel: tuple[float, float], robot_v: tuple[float, float], speed: float, heading: float) -> float:
    """Closest approach over the next 20 s of the robot seen from me walking along `heading`, by brute force."""
    t = np.linspace(0.0, 20.0, 200_001)
    return float(
        np.min(np.hypot(rel[0] + (robot_v[0] - speed * math.cos(heading)) * t, rel[1] + (robot_v[1] - speed * math.sin(heading)) * t))
    )


@pytest.mark.parametrize(
    ("rel", "robot_v", "wish"),
    [((3.0, -0.95), (0.0, 0.0), (1.0, 0.0)), ((2.0, 0.1), (0.0, 0.0), (1.0, 0.0)), ((1.5, 1.2), (0.0, -0.8), (0.8, 0.6)), ((2.5, -0.4), (0.5, 0.0), (1.0, 0.1)), ((-1.0, 2.0), (0.3, -0.6), (-0.3, 1.1))],
)  # fmt: skip
def test_within_the_onset_distance_it_takes_the_nearest_heading_that_passes_the_robot_at_its_clearance(rel, robot_v, wish) -> None:
    """_keep_clear: if walking where it wishes would bring the robot (at its seen velocity) nearer
    than its clearance, it takes the heading nearest the wish (in 2.5 deg steps) that does not;
    the wish's strength is kept."""
    person = _still_person()
    person.perception.velocity = robot_v
    clearance, speed = person.cfg.behaviour.personal_distance, FIELD.walk_speed
    robot = Pose(rel[0], rel[1], 0.0)
    vx, vy = person._keep_clear(wish[0], wish[1], robot, speed, FIELD)
    assert math.hypot(vx, vy) == pytest.approx(math.hypot(*wish), rel=1e-12)
    wished = math.atan2(wish[1], wish[0])
    assert _passing_distance(rel, robot_v, speed, wished) < clearance - 0.01  # the wish itself would pass too near
    off = math.remainder(math.atan2(vy, vx) - wished, 2 * math.pi)
    assert math.degrees(off) / 2.5 == pytest.approx(round(math.degrees(off) / 2.5), abs=1e-6)
    assert _passing_distance(rel, robot_v, speed, wished + off) >= clearance - 1e-3
    for k in range(1, round(abs(math.degrees(off)) / 2.5)):  # every nearer heading, either side, passes too near
        for side in (1.0, -1.0):
            assert _passing_distance(rel, robot_v, speed, wished + side * math.radians(2.5 * k)) < clearance + 1e-3


def test_beyond_the_onset_distance_it_keeps_its_wish() -> None:
    """Further than the onset distance (3.6 m) it does not steer around the robot, even straight
    ahead; a behaviour without an onset distance steers at any distance."""
    person = _still_person()
    onset = person.cfg.behaviour.onset_distance
    for robot, wish in ((Pose(onset + 0.5, 0.3, 0.0), (1.0, 0.0)), (Pose(0.3, onset + 0.5, 0.0), (0.0, 1.0))):
        assert person._keep_clear(wish[0], wish[1], robot, FIELD.walk_speed, FIELD) == wish
    anywhere = _still_person(behaviour=PARTICIPANT_BEHAVIOUR.model_copy(update={"onset_distance": None}))
    assert anywhere._keep_clear(1.0, 0.0, Pose(onset + 0.5, 0.3, 0.0), FIELD.walk_speed, FIELD) != (1.0, 0.0)


def test_the_object_is_held_its_offset_in_front_of_the_robot() -> None:
    for yaw in (0.0, 0.7, 2.4, -2.0):
        robot = Pose(1.0, -2.0, yaw)
        ox, oy = object_position(robot, FIELD)
        assert math.hypot(ox - robot.x, oy - robot.y) == pytest.approx(FIELD.object_offset, rel=1e-12)
        assert math.atan2(oy - robot.y, ox - robot.x) == pytest.approx(yaw, abs=1e-12)


def test_the_model_robot_exposes_the_grid_its_estimator_searches() -> None:
    robot = ModelRobot(ModelRobotConfig(psi=0.005), Pose(0.0, 0.0, 0.0))
    assert robot.grid is robot.estimator.grid  # the benchmark (hai bench model) searches on it


def test_its_keys_turn_toward_the_wish_outside_the_deadband_and_walk_unless_far_off_or_held_back() -> None:
    """_keys: A (left) or D (right) while the heading error exceeds the deadband, turning no faster
    than the avatar (and not past the wish); W while the error is within walk_angle and the wish
    is at least `hesitate` times the goal weight; nothing held for no wish."""
    person = _still_person(deadband_deg=2.0, walk_angle_deg=30.0, hesitate=0.3)
    full = FIELD.turn_speed

    def keys(deg: float, strength: float = 2.0, w: float = 2.0) -> tuple[str, float, float]:
        a = math.radians(deg)
        fwd, turn = person._keys(strength * math.cos(a), strength * math.sin(a), w, FIELD)
        return person.keys, fwd, turn

    assert keys(20.0) == ("WA", FIELD.walk_speed, full)
    assert keys(-20.0) == ("WD", FIELD.walk_speed, -full)
    assert keys(1.0) == ("W", FIELD.walk_speed, 0.0)
    k, fwd, turn = keys(3.0)  # less than one tick's turn away: only as far as the wish
    assert (k, fwd) == ("WA", FIELD.walk_speed) and turn == pytest.approx(math.radians(3.0) / 0.05)
    assert keys(90.0) == ("A", 0.0, full)  # far off: it turns in place
    assert keys(-150.0) == ("D", 0.0, -full)
    assert keys(1.0, strength=0.5, w=2.0) == ("", 0.0, 0.0)  # 0.5 < 0.3 * 2: held back, it stops
    assert keys(1.0, strength=0.7, w=2.0) == ("W", FIELD.walk_speed, 0.0)
    person._keys(0.0, 0.0, 2.0, FIELD)
    assert (person.keys, person._keys(0.0, 0.0, 2.0, FIELD)) == ("", (0.0, 0.0))


def test_a_new_participant_sees_the_robot_standing_still_until_it_has_seen_it_move() -> None:
    """Before its first task too, the robot's seen velocity starts from zero: a new participant's
    first steps beside a still robot are those of one that has just begun a task (new_task)."""
    new, begun = (_still_person(psi=0.0, perception=EXACT) for _ in range(2))
    begun.new_task()
    robot = Pose(2.0, 0.3, math.pi)  # ahead, within the onset distance: _keep_clear predicts its passing
    for _ in range(3):
        assert new.step((6.0, 0.0), False, robot, robot, FIELD) == begun.step((6.0, 0.0), False, robot, robot, FIELD)
        assert new.keys == begun.keys


def test_toward_the_object_it_walks_where_its_approach_state_and_the_objects_goal_weight_send_it() -> None:
    """A step in an object task follows want() for the object task: the object's goal weight plus
    K c grad I with c its approach state (here drawn toward the robot beside its path), where its
    running state (wary) would turn it away and the goal alone would not turn it at all."""
    person = _still_person(
        psi=0.0,
        perception=EXACT,
        social_gain=3.0,
        goal_weight_object=0.5,
        initial=State(c=-0.8, a=-0.8),
        approach_state=State(c=0.8, a=0.8),
    )
    target, robot = (4.0, 0.0), Pose(1.5, 1.2, -math.pi / 2)
    vx, vy, _ = person.want(target, True, robot)
    assert math.atan2(vy, vx) > math.radians(person.cfg.deadband_deg)  # the wish it should act on turns left
    assert person.want(target, False, robot)[1] < 0 < person.want(target, True, robot)[1]
    pose = person.step(target, True, robot, robot, FIELD)
    assert "A" in person.keys and pose.yaw > 0.0


def _toward(p: tuple[float, float], deg: float) -> tuple[float, float]:
    a = math.radians(deg)
    return p[0] + 3.0 * math.cos(a), p[1] + 3.0 * math.sin(a)


def test_it_slides_along_the_robot_as_the_servers_two_sub_steps_each_blocked_by_the_robot() -> None:
    """Walking obliquely into a still robot's stop distance, it ends where the server's avatar
    would: move_avatar twice over 25 ms with the robot blocking each sub-step (the robot blocks
    at every sub-step, not only once at the end of the tick)."""
    b = PARTICIPANT_BEHAVIOUR.model_copy(update={"min_distance": 0.0})
    robot = Pose(0.0, 0.0, 0.0)
    start = Pose(-0.5, -0.02, math.radians(35.0))  # touching the robot's 0.5 m, heading past its side
    person = _still_person(at=start, psi=0.0, social_gain=0.0, perception=EXACT, behaviour=b)
    got = person.step(_toward((start.x, start.y), 35.0), True, robot, robot, FIELD)
    assert person.keys == "W"  # facing its wish: it walks without turning
    server = start
    for _ in range(2):
        server = move_avatar(server, FIELD.walk_speed * 0.025, 0.0, FIELD, (robot.x, robot.y))
    assert (got.x, got.y, got.yaw) == pytest.approx((server.x, server.y, server.yaw), abs=1e-12)
    assert math.hypot(got.x - start.x, got.y - start.y) > 0.02  # it did slide, not stop


def test_squeezed_between_a_pole_and_the_robot_it_still_ends_no_nearer_the_robot_than_the_stop_distance() -> None:
    """Its own minimum distance (0.8 m) pushes it away from the robot into a pole's stop circle; the
    pole's push back must not carry it inside the robot's stop_robot (0.5 m), which the server's
    avatar can never cross: the robot is blocked last, as in the server's `block`."""
    b = PARTICIPANT_BEHAVIOUR.model_copy(update={"min_distance": 0.8})
    robot = Pose(6.54, 0.61, 0.0)
    start = Pose(6.74, 0.15, math.radians(39.0))  # 0.30 m from pole 4 at (7, 0), 0.50 m from the robot
    assert FIELD.poles[4] == (7.0, 0.0)
    person = _still_person(at=start, psi=0.0, social_gain=0.0, perception=EXACT, behaviour=b)
    got = person.step(_toward((start.x, start.y), 39.0), True, robot, robot, FIELD)
    assert person.keys == "W"
    assert math.hypot(got.x - robot.x, got.y - robot.y) >= FIELD.stop_robot - 1e-9
