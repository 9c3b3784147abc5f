"""Agents and the phase engine: determinism, bounds, distances, the protocol's task flow."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from model.agents import ModelRobot, RandomWalker, SimulatedParticipant, StillRobot
from model.field import Stride, walk
from model.geometry import Pose, relative
from model.params import DT, FieldConfig, ParticipantConfig, PopulationConfig, Spread, State
from model.protocol import robot_seed, trial_targets
from model.robots import ModelRobotConfig, RandomWalkerConfig, StillConfig, make_robot
from model.simulation import draw_participant, run_phase, simulate_pair
from model.trial import PhaseRun

OBJECT = "object"

FIELD = FieldConfig()
CONDITIONS = [ModelRobotConfig(psi=0.001), ModelRobotConfig(psi=0.01), RandomWalkerConfig()]


def one_trial(cond: ModelRobotConfig | RandomWalkerConfig, seed: int) -> list:
    rng = np.random.default_rng(seed)
    robot = make_robot(cond, FIELD, rng)
    person = SimulatedParticipant(draw_participant(PopulationConfig(), rng), Pose(*FIELD.start), rng)
    return run_phase(PhaseRun(trial_targets(seed, FIELD), FIELD, robot, person.pose), person).records


@pytest.mark.parametrize("cond", CONDITIONS, ids=["psi=0.001", "psi=0.01", "RW"])
def test_same_seed_gives_the_same_trajectory(cond) -> None:
    a, b = one_trial(cond, 3), one_trial(cond, 3)
    assert a == b
    assert a != one_trial(cond, 4)


@pytest.mark.parametrize("cond", CONDITIONS, ids=["psi=0.001", "psi=0.01", "RW"])
def test_a_simulated_trial_finishes_all_ten_tasks_and_keeps_its_distance(cond) -> None:
    recs = one_trial(cond, 11)
    assert [r.task for r in recs if "reached" in r.events] == list(range(1, 11))
    assert [r.tick for r in recs] == list(range(len(recs)))
    d = [math.hypot(r.participant.x - r.robot.x, r.participant.y - r.robot.y) for r in recs]
    assert min(d) >= ParticipantConfig().behaviour.min_distance - 1e-9


def test_robot_is_home_facing_the_participant_at_every_task_start() -> None:
    recs = one_trial(ModelRobotConfig(psi=0.005), 5)
    starts = [(i, r) for i, r in enumerate(recs) if "task_start" in r.events]
    assert len(starts) == 10
    for i, r in starts:
        before = recs[i - 1].participant if i else r.participant
        # The first tick already moves the robot one step from home: within one step of it.
        assert math.hypot(r.robot.x - FIELD.home[0], r.robot.y - FIELD.home[1]) <= 0.8 * 0.05 + 1e-9
        assert relative(Pose(FIELD.home[0], FIELD.home[1], r.robot.yaw), before).theta_ij < math.radians(10)


def test_the_model_robot_resets_its_state_each_task() -> None:
    recs = one_trial(ModelRobotConfig(psi=0.01), 2)
    for r in recs:
        if "task_start" in r.events:
            assert max(abs(r.robot_state[0] - 0.5), abs(r.robot_state[1] - 0.5)) <= 0.01 * 2 + 1e-9


@settings(deadline=None, max_examples=15)
@given(seed=st.integers(0, 10_000))
def test_the_random_walker_stays_in_the_field(seed: int) -> None:
    rng = np.random.default_rng(seed)
    rw = RandomWalker(RandomWalkerConfig(), Pose(0.0, 0.0, 0.0), rng)
    still = Pose(-6.4, 0.0, 0.0)
    hx, hy = FIELD.width / 2 - FIELD.wall_margin, FIELD.height / 2 - FIELD.wall_margin
    for _ in range(4000):
        p = rw.step(still, still, FIELD)
        assert abs(p.x) <= hx + 1e-9 and abs(p.y) <= hy + 1e-9


@settings(deadline=None, max_examples=20)
@given(
    s1=st.tuples(st.floats(-1, 1), st.floats(-1, 1)),
    s2=st.tuples(st.floats(-1, 1), st.floats(-1, 1)),
    psi1=st.floats(-0.05, 0.05),
    psi2=st.floats(-0.05, 0.05),
    r=st.floats(0.7, 6.0),
    yaw1=st.floats(-math.pi, math.pi),
    yaw2=st.floats(-math.pi, math.pi),
)
def test_no_two_model_agents_ever_come_closer_than_the_minimum_distance(s1, s2, psi1, psi2, r, yaw1, yaw2) -> None:
    a = ModelRobot(ModelRobotConfig(psi=psi1, initial=State(c=s1[0], a=s1[1])), Pose(0.0, 0.0, yaw1))
    b = ModelRobot(ModelRobotConfig(psi=psi2, initial=State(c=s2[0], a=s2[1])), Pose(r, 0.0, yaw2))
    poses = simulate_pair(a, b, 200, FIELD)
    d = np.hypot(poses[:, 0, 0] - poses[:, 1, 0], poses[:, 0, 1] - poses[:, 1, 1])
    assert d.min() >= 0.6 - 1e-9


def test_skip_ends_the_task_with_a_skipped_event() -> None:
    phase = PhaseRun(["pole:4", "pole:2"], FIELD, StillRobot(Pose(0, 0, 0)), Pose(*FIELD.start))
    first = phase.step(Pose(*FIELD.start))
    phase.skip()
    second = phase.step(Pose(*FIELD.start))
    third = phase.step(Pose(*FIELD.start))
    assert first.events == ("task_start",) and second.events == ("skipped",)
    assert (second.task, third.task) == (1, 2) and third.events == ("task_start",)


def test_object_targets_need_a_robot() -> None:
    with pytest.raises(ValueError, match="need a robot"):
        PhaseRun([OBJECT], FIELD, None, Pose(*FIELD.start))


def test_a_phase_resumed_mid_task_goes_on_without_a_second_task_start() -> None:
    robot = ModelRobot(ModelRobotConfig(psi=0.01), Pose(3.0, 3.0, 0.0))
    phase = PhaseRun(["pole:4", "pole:2"], FIELD, robot, Pose(*FIELD.start))
    here = Pose(-2.0, 1.0, 0.3)
    phase.resume_at(task_index=0, tick=120, participant=here, mid_task=True)
    assert math.hypot(robot.pose.x - FIELD.home[0], robot.pose.y - FIELD.home[1]) == 0.0
    rec = phase.step(here)
    assert (rec.tick, rec.task, rec.events) == (120, 1, ())
    # Restored between tasks, the next task starts properly.
    phase.resume_at(task_index=1, tick=200, participant=here, mid_task=False)
    assert phase.step(here).events == ("task_start",)


def _far(rw: RandomWalker) -> Pose:
    """The participant far away, so the walker's minimum distance never confines it."""
    return Pose(-rw.pose.x + 50.0, 50.0, 0.0)


def test_the_random_walker_moves_at_its_speed_with_the_configured_heading_diffusion() -> None:
    """Away from walls each step is speed * DT long along the new heading, and the heading's
    increments are normal with SD heading_sigma * sqrt(DT) (a Brownian heading)."""
    cfg = RandomWalkerConfig(speed=0.8, heading_sigma=1.0)
    rng = np.random.default_rng(7)
    rw = RandomWalker(cfg, Pose(0.0, 0.0, 0.0), rng)
    turns = []
    for _ in range(3000):
        rw.reset(Pose(0.0, 0.0, rw.pose.yaw))  # stay at the centre: no wall, no participant
        before = rw.pose
        after = rw.step(_far(rw), _far(rw), FIELD)
        assert math.hypot(after.x - before.x, after.y - before.y) == pytest.approx(cfg.speed * DT, rel=1e-9)
        assert math.atan2(after.y - before.y, after.x - before.x) == pytest.approx(after.yaw, abs=1e-9)
        turns.append(math.atan2(math.sin(after.yaw - before.yaw), math.cos(after.yaw - before.yaw)))
    sd = float(np.std(turns))
    # 3000 draws: the sample SD is within ~2.6 % of the truth at 99.9 %.
    assert sd == pytest.approx(cfg.heading_sigma * math.sqrt(DT), rel=0.05)
    assert abs(float(np.mean(turns))) < 4 * sd / math.sqrt(len(turns))


@pytest.mark.parametrize("axis", ["x", "y"])
def test_the_random_walker_turns_back_toward_the_centre_only_within_its_wall_margin(axis: str) -> None:
    """Within wall_margin of a wall (inside the body margin) it turns toward the centre at up
    to 90 deg/s on top of its diffusion; just outside that band it does not."""
    cfg = RandomWalkerConfig(heading_sigma=0.0, wall_margin=1.0)
    edge = (FIELD.width if axis == "x" else FIELD.height) / 2 - FIELD.wall_margin - cfg.wall_margin
    outward = 0.0 if axis == "x" else math.pi / 2
    for inside, expect_turn in ((edge + 0.05, True), (edge - 0.05, False)):
        start = Pose(inside, 0.0, outward) if axis == "x" else Pose(0.0, inside, outward)
        rw = RandomWalker(cfg, start, np.random.default_rng(0))
        rw.pose = start  # reset() draws a random heading; face the wall
        after = rw.step(_far(rw), _far(rw), FIELD)
        turn = abs(math.atan2(math.sin(after.yaw - outward), math.cos(after.yaw - outward)))
        if expect_turn:
            assert turn == pytest.approx(math.pi / 2 * DT, rel=1e-9)  # the full 90 deg/s toward the centre
        else:
            assert turn == pytest.approx(0.0, abs=1e-12)
    # Mirrored: the far wall, the same rule.
    start = Pose(-edge - 0.05, 0.0, math.pi) if axis == "x" else Pose(0.0, -edge - 0.05, -math.pi / 2)
    rw = RandomWalker(cfg, start, np.random.default_rng(0))
    rw.pose = start
    after = rw.step(_far(rw), _far(rw), FIELD)
    assert abs(math.atan2(math.sin(after.yaw - start.yaw), math.cos(after.yaw - start.yaw))) == pytest.approx(math.pi / 2 * DT, rel=1e-9)


@pytest.mark.parametrize("off", [0.5, -0.5])
def test_the_random_walker_turns_the_shorter_way_toward_the_centre_at_90_deg_per_s(off: float) -> None:
    """Facing out of the field a little to one side, it turns back the shorter way round."""
    cfg = RandomWalkerConfig(heading_sigma=0.0, wall_margin=1.0)
    x = FIELD.width / 2 - FIELD.wall_margin - 0.5
    start = Pose(x, 0.0, off)
    rw = RandomWalker(cfg, start, np.random.default_rng(0))
    rw.pose = start
    after = rw.step(_far(rw), _far(rw), FIELD)
    # The centre is behind it: from heading +0.5 the shorter way is further left (+), from -0.5 right (-).
    assert after.yaw - off == pytest.approx(math.copysign(math.pi / 2 * DT, off), rel=1e-9)


def test_the_random_walker_starts_each_task_facing_a_uniformly_random_direction() -> None:
    """reset() draws the start heading uniformly on the whole circle, so that a walker never
    tends to set off toward one side of the field (or toward the participant)."""
    rw = RandomWalker(RandomWalkerConfig(), Pose(0.0, 0.0, 0.0), np.random.default_rng(11))
    yaws = []
    for _ in range(2000):
        rw.reset(Pose(1.0, 2.0, 0.0))
        assert (rw.pose.x, rw.pose.y) == (1.0, 2.0)
        yaws.append(rw.pose.yaw)
    share, _ = np.histogram(yaws, bins=8, range=(-math.pi, math.pi))
    # 2000 draws: each eighth of the circle holds 12.5 % of them, give or take 3 % (4 SD).
    assert np.all(np.abs(share / len(yaws) - 0.125) < 0.03), share


def test_simulate_pair_confines_both_agents_to_the_field() -> None:
    """Two walkers set off straight at opposite walls: with the field given, neither leaves it."""
    cfg = RandomWalkerConfig(heading_sigma=0.0, wall_margin=0.0)  # no turning back: the walls must hold them
    hx, hy = FIELD.width / 2 - FIELD.wall_margin, FIELD.height / 2 - FIELD.wall_margin
    a = RandomWalker(cfg, Pose(0.0, 0.0, 0.0), np.random.default_rng(1))
    b = RandomWalker(cfg, Pose(0.0, 0.0, 0.0), np.random.default_rng(2))
    a.pose, b.pose = Pose(hx - 0.5, 1.0, 0.0), Pose(-hx + 0.5, -1.0, math.pi)
    poses = simulate_pair(a, b, 100, FIELD)  # 100 ticks at 0.8 m/s: 4 m, well past each wall
    assert np.all(np.abs(poses[:, :, 0]) <= hx + 1e-9) and np.all(np.abs(poses[:, :, 1]) <= hy + 1e-9)
    assert poses[-1, 0, 0] == pytest.approx(hx) and poses[-1, 1, 0] == pytest.approx(-hx)  # they did reach the walls


def test_a_drawn_participant_takes_each_trait_from_its_own_spread() -> None:
    """Each trait is drawn from the population's spread for that trait: with no spread every
    trait is its spread's mean, and the clearance sets the personal distance (and the minimum
    distance, where it is the smaller)."""
    base = ParticipantConfig()
    means = dict(psi=-0.02, c0=0.15, a0=-0.45, goal_weight_pole=1.3, goal_weight_object=0.7, clearance=0.45,
                 social_gain=2.2, deadband_deg=4.0, walk_angle_deg=55.0)  # fmt: skip
    assert means["clearance"] < base.behaviour.min_distance
    pop = PopulationConfig(**{k: Spread(mean=v) for k, v in means.items()})
    p = draw_participant(pop, np.random.default_rng(0))
    assert (p.psi, p.initial.c, p.initial.a) == (means["psi"], means["c0"], means["a0"])
    got = {k: getattr(p, k) for k in ("goal_weight_pole", "goal_weight_object", "social_gain", "deadband_deg", "walk_angle_deg")}
    assert got == {k: means[k] for k in got}
    assert p.behaviour.personal_distance == means["clearance"] and p.behaviour.min_distance == means["clearance"]
    assert p.behaviour.model_copy(update={"personal_distance": 0.0, "min_distance": 0.0}) == base.behaviour.model_copy(
        update={"personal_distance": 0.0, "min_distance": 0.0}
    )  # nothing else of the behaviour changes


def test_drawn_traits_are_normal_with_the_spreads_mean_and_sd_clipped_to_its_bounds() -> None:
    rng = np.random.default_rng(5)
    free = PopulationConfig(psi=Spread(mean=-0.01, sd=0.003))
    psi = np.array([draw_participant(free, rng).psi for _ in range(2000)])
    # 2000 draws: the sample mean is within 4 standard errors, the SD within ~8 % at 99.9 %.
    assert abs(psi.mean() + 0.01) < 4 * 0.003 / math.sqrt(psi.size)
    assert psi.std() == pytest.approx(0.003, rel=0.08)
    clipped = PopulationConfig(psi=Spread(mean=-0.01, sd=0.003, low=-0.012, high=-0.009))
    psi = np.array([draw_participant(clipped, rng).psi for _ in range(500)])
    assert psi.min() == -0.012 and psi.max() == -0.009


def test_the_random_walkers_path_from_a_recorded_seed_is_frozen_because_logs_are_re_run_from_it() -> None:
    """`hai resimulate` rebuilds a logged RW trial's robot from its recorded seed and compares
    it with the logged path, so a change to how the walker draws its heading noise (its sign,
    its scale, the order of the draws) silently breaks the check of every trial logged before
    it. The pose was recorded once (2026-12-16, 400 ticks from home, touching the wall band)
    and must never be edited to make a change pass."""
    rw = RandomWalker(RandomWalkerConfig(), Pose(*FIELD.home, 0.0), np.random.default_rng(robot_seed(20261216, 1)))
    far = Pose(-7.0, -5.0, 0.0)
    for _ in range(400):
        p = rw.step(far, far, FIELD)
    assert tuple(p) == pytest.approx((-1.3147244049143738, 5.39960554759958, -0.8015370783150653), rel=1e-9, abs=1e-12)


def test_a_task_the_simulated_participant_cannot_finish_is_skipped_after_the_cap_and_counted() -> None:
    """run_phase's cap: after max_task_ticks ticks of one task it skips the task and counts it."""
    rng = np.random.default_rng(0)
    person = SimulatedParticipant(draw_participant(PopulationConfig(), rng), Pose(*FIELD.start), rng)
    res = run_phase(
        PhaseRun(["pole:4", "pole:1", "pole:3"], FIELD, StillRobot(Pose(*FIELD.home, 0.0)), person.pose), person, max_task_ticks=7
    )
    assert res.timed_out_tasks == 3
    assert [sum(1 for r in res.records if r.task == t) for t in (1, 2, 3)] == [7, 7, 7]  # the 7th tick ends it
    assert [r.task for r in res.records if "skipped" in r.events] == [1, 2, 3]


def test_make_robot_puts_each_condition_at_the_fields_home() -> None:
    field = FieldConfig(home=(1.5, -2.0))
    for cond in [ModelRobotConfig(psi=0.005), RandomWalkerConfig(), StillConfig()]:
        robot = make_robot(cond, field, np.random.default_rng(0))
        assert (robot.pose.x, robot.pose.y) == (1.5, -2.0)
        assert isinstance(robot.pose.yaw, float)
    assert make_robot(StillConfig(), field, np.random.default_rng(0)).pose.yaw == 0.0  # a still robot faces +x


def test_a_fleeing_model_robot_is_kept_inside_the_field() -> None:
    """A model robot that avoids (c = a = -1) a participant closing in from the centre backs
    into the wall; the field's walls stop it."""
    hx = FIELD.width / 2 - FIELD.wall_margin
    robot = ModelRobot(ModelRobotConfig(psi=0.0, initial=State(c=-1.0, a=-1.0)), Pose(hx - 0.3, 0.0, math.pi))
    person = Pose(hx - 1.5, 0.0, 0.0)
    xs = []
    for _ in range(200):
        robot.step(person, person, FIELD)
        xs.append(robot.pose.x)
    assert max(xs) <= hx + 1e-9
    assert max(xs) == pytest.approx(hx)  # it did reach the wall


def test_the_recorded_social_state_is_the_approach_state_toward_the_object_and_the_running_state_otherwise() -> None:
    rng = np.random.default_rng(0)
    cfg = ParticipantConfig(initial=State(c=-0.4, a=-0.2), psi=0.0)
    person = SimulatedParticipant(cfg, Pose(*FIELD.start), rng)
    res = run_phase(PhaseRun([OBJECT, "pole:4"], FIELD, StillRobot(Pose(*FIELD.home, 0.0)), person.pose), person, max_task_ticks=5)
    approach = (cfg.approach_state.c, cfg.approach_state.a)
    assert [s for s, r in zip(res.participant_states, res.records) if r.task == 1] == [approach] * 5
    assert [s for s, r in zip(res.participant_states, res.records) if r.task == 2] == [(-0.4, -0.2)] * 5


def test_the_robot_is_reset_to_the_fields_home_facing_the_participant_at_each_task_start() -> None:
    field = FieldConfig(home=(1.5, -2.0))
    robot = ModelRobot(ModelRobotConfig(psi=0.005), Pose(4.0, 4.0, 0.0))
    here = Pose(*field.start)
    phase = PhaseRun(["pole:4", "pole:1"], field, robot, here)
    assert phase.prepare() is True and phase.prepare() is False  # only a task's first tick begins it
    assert (robot.pose.x, robot.pose.y) == (1.5, -2.0)
    assert robot.pose.yaw == pytest.approx(math.atan2(here.y + 2.0, here.x - 1.5))


def test_the_object_is_reached_within_reach_object_of_the_robot_in_any_direction() -> None:
    robot = StillRobot(Pose(1.0, 1.0, 0.0))
    phase = PhaseRun([OBJECT], FIELD, robot, Pose(*FIELD.start))
    r = FIELD.reach_object
    for dx, dy in [(0.0, 0.99 * r), (0.99 * r, 0.0), (0.7 * r, -0.7 * r)]:
        assert phase.reached(Pose(1.0 + dx, 1.0 + dy, 0.0))
    for dx, dy in [(0.0, 1.01 * r), (1.01 * r, 0.0), (0.72 * r, -0.72 * r)]:
        assert not phase.reached(Pose(1.0 + dx, 1.0 + dy, 0.0))


def test_a_phase_that_is_over_refuses_another_tick() -> None:
    phase = PhaseRun(["pole:4"], FIELD, None, Pose(*FIELD.start))
    phase.step(Pose(*FIELD.start))
    phase.skip()
    phase.step(Pose(*FIELD.start))
    assert phase.done
    with pytest.raises(RuntimeError) as over:
        phase.step(Pose(*FIELD.start))
    assert str(over.value) == "the phase is over"


def test_each_tick_records_the_model_robots_estimate_and_none_for_a_robot_without_one() -> None:
    robot = ModelRobot(ModelRobotConfig(psi=0.005), Pose(0.0, 0.0, 0.0))
    phase = PhaseRun(["pole:4"], FIELD, robot, Pose(*FIELD.start))
    p = Pose(*FIELD.start)
    for _ in range(5):
        p = Pose(p.x + 0.05, p.y, p.yaw)
        assert phase.step(p).robot_est == robot.est
    assert PhaseRun(["pole:4"], FIELD, StillRobot(Pose(0.0, 0.0, 0.0)), p).step(p).robot_est is None


def test_a_phases_robot_is_kept_inside_the_field() -> None:
    """PhaseRun steps its robot within the phase's field: a walker heading straight for a wall stops there."""
    cfg = RandomWalkerConfig(heading_sigma=0.0, wall_margin=0.0)
    rw = RandomWalker(cfg, Pose(*FIELD.home, 0.0), np.random.default_rng(3))
    phase = PhaseRun(["pole:4"], FIELD, rw, Pose(*FIELD.start))
    hx, hy = FIELD.width / 2 - FIELD.wall_margin, FIELD.height / 2 - FIELD.wall_margin
    far = Pose(*FIELD.start)
    xy = np.array([(r.robot.x, r.robot.y) for r in (phase.step(far) for _ in range(300))])  # 12 m at 0.8 m/s
    assert np.all(np.abs(xy[:, 0]) <= hx + 1e-9) and np.all(np.abs(xy[:, 1]) <= hy + 1e-9)
    assert np.any(np.isclose(np.abs(xy[:, 0]), hx) | np.isclose(np.abs(xy[:, 1]), hy))  # it did reach a wall


def test_the_model_robot_sees_the_participants_move_between_ticks() -> None:
    """Each tick the robot observes the participant's move since the last tick: one walking
    straight at it is estimated as approaching (c_hat > 0), one standing still is not."""
    ests = []
    for speed in (0.06, 0.0):
        robot = ModelRobot(ModelRobotConfig(psi=0.005), Pose(0.0, 0.0, 0.0))
        phase = PhaseRun(["pole:4"], FIELD, robot, Pose(-3.0, 0.0, 0.0))
        p = Pose(-3.0, 0.0, 0.0)
        for _ in range(15):
            p = Pose(p.x + speed, 0.0, 0.0)
            rec = phase.step(p)
        ests.append(rec.robot_est[0])
    assert ests[0] > 0.2 and abs(ests[1]) < 0.2, ests


def test_a_phase_without_targets_is_refused_saying_so() -> None:
    with pytest.raises(ValueError) as refused:
        PhaseRun([], FIELD, None, Pose(*FIELD.start))
    assert str(refused.value) == "a phase needs at least one target"
    with pytest.raises(ValueError) as refused:
        PhaseRun([OBJECT], FIELD, None, Pose(*FIELD.start))
    assert str(refused.value) == "object targets need a robot"


def test_a_phase_resumed_mid_task_is_capped_from_its_resumption() -> None:
    rng = np.random.default_rng(0)
    person = SimulatedParticipant(draw_participant(PopulationConfig(), rng), Pose(*FIELD.start), rng)
    phase = PhaseRun(["pole:4", "pole:1"], FIELD, StillRobot(Pose(*FIELD.home, 0.0)), person.pose)
    phase.resume_at(task_index=0, tick=50, participant=person.pose, mid_task=True)
    res = run_phase(phase, person, max_task_ticks=7)
    assert [sum(1 for r in res.records if r.task == t) for t in (1, 2)] == [7, 7] and res.timed_out_tasks == 2


def test_the_robot_does_not_see_the_move_between_a_tasks_last_row_and_the_next_tasks_first() -> None:
    """That move belongs to neither task (docs/DATA.md): on the next task's first tick the robot,
    just sent home, sees the participant standing, as on a phase's very first tick, though the
    same 6 cm within a task would move its estimate."""
    cfg = ModelRobotConfig(psi=0.005)
    last, first = Pose(-2.0, 0.0, 0.0), Pose(-1.94, 0.0, 0.0)  # the first task skipped here, then 6 cm toward home
    phase = PhaseRun(["pole:4", "pole:1"], FIELD, ModelRobot(cfg, Pose(0.0, 0.0, 0.0)), Pose(-3.0, 0.0, 0.0))
    phase.skip()
    assert phase.step(last).events == ("task_start", "skipped")
    rec = phase.step(first)
    assert rec.task == 2 and rec.events == ("task_start",)
    # The robot's home pose faces the participant along -x either way.
    alone = PhaseRun(["pole:1"], FIELD, ModelRobot(cfg, Pose(0.0, 0.0, 0.0)), first).step(first)
    assert (rec.robot_est, rec.robot) == (alone.robot_est, alone.robot)
    seen = PhaseRun(["pole:1"], FIELD, ModelRobot(cfg, Pose(0.0, 0.0, 0.0)), last)
    seen.step(last)
    assert seen.step(first).robot_est != alone.robot_est


def test_a_step_with_strides_walks_them_blocked_by_the_robot_where_it_stood_then_steps() -> None:
    # Walking into a still robot 1 m ahead: the strides stop at the stop distance, the record
    # says so, gives the face's world yaw and the target after the tick.
    start = Pose(-2.0, 0.0, 0.0)
    robot = StillRobot(Pose(-1.0, 0.0, math.pi))
    phase = PhaseRun(["pole:4", "pole:2"], FIELD, robot, start)
    strides = [Stride(0.01 * (i + 1), 0.05, 0.0) for i in range(40)]  # 2 m asked for
    rec = phase.step(start, strides, face_offset=3.0)
    walked, bumps = walk(start, strides, FIELD, (-1.0, 0.0))
    assert rec.participant == walked and rec.bumped and bumps
    assert rec.participant.x == pytest.approx(-1.0 - FIELD.stop_robot, abs=1e-6)
    assert rec.face_yaw == pytest.approx(math.atan2(math.sin(3.0), math.cos(3.0)))
    assert rec.next_target == "pole:4"
    phase.skip()
    assert phase.step(rec.participant).next_target == "pole:2"
    phase.skip()
    last = phase.step(rec.participant)
    assert last.next_target is None and phase.done and not last.bumped and last.face_yaw is None
