"""experiments/simulation/perception_sources.py: open-loop replays of the participant's perception on its own ticks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from experiments.simulation.perception import _people, _trial, perception_check
from experiments.simulation.perception_sources import VARIANTS, _rng, perception_sources, replay, sources_table

pytestmark = pytest.mark.slow

CONDITIONS = ("psi=0.001", "RW")


def test_the_replay_of_its_own_perception_is_what_it_saw_in_the_trial() -> None:
    person = _people(2, len(CONDITIONS), "keyboard")[1]
    participant, _ = _trial(person, "RW", 2, 2, record=True)
    obs = participant.observations or []
    assert obs and participant.views
    r = replay(participant.views, person, person.perception, _rng(2, 2))
    assert int(r["seen"].sum()) == len(obs)
    # Its own h on the replayed poses is its h in the trial: the last seen estimate.
    assert r["a_seen"][r["seen"]][-1] == participant.est[1]
    # Another perception sees other poses on the same ticks.
    other = replay(participant.views, person, person.perception.model_copy(update={"heading_sd_deg": 0.0}), _rng(2, 2))
    assert (other["seen"] == r["seen"]).all() and not np.array_equal(other["a_seen"], r["a_seen"])


def test_the_literature_variant_is_the_perception_check_and_exact_perception_has_r_one() -> None:
    variants = {"literature": VARIANTS["literature"], "exact": {"model": "exact"}, "all-seeing": VARIANTS["all-seeing"]}
    got = perception_sources(seeds=(3,), conditions=CONDITIONS, variants=variants)
    check = perception_check(seeds=(3,), conditions=CONDITIONS)
    lit = got["variants"]["literature"]
    assert lit["accept_corr"] == check["accept_corr"] and lit["speed_error_sd"] == pytest.approx(check["speed_error_sd"], abs=1e-4)
    assert got["variants"]["exact"]["accept_corr"] == 1.0 and got["variants"]["exact"]["state_corr"] == 1.0
    # All round it reads the robot's move on every tick within the onset distance but a task's first.
    assert got["variants"]["all-seeing"]["seen_share"] > 0.99 > 0.9 > lit["seen_share"]
    assert set(lit["per_condition"]) == set(CONDITIONS) and lit["over_seeds"]["accept_corr"]["mean"] == lit["accept_corr"]
    assert all(not math.isnan(lit[k]) for k in ("accept_corr", "accept_corr_smoothed", "state_corr", "true_sd"))
    table = sources_table(got).splitlines()
    assert len(table) == 2 + len(variants) and table[2].startswith(f"| literature | {lit['accept_corr']:.2f}, ")
