"""`hai bench fit --cache`: a seed already fitted is read back, not fitted again, and summarised with the others."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from experiments.fitting.fit import FitSettings
from experiments.fitting.fit_recovery import POOLED_COLUMNS, RECOVERY_POPULATION, recovery


def _seed_file(cache: Path, seed: int, rng: np.random.Generator, population: dict, temperature: float | None = None) -> None:
    n = 30
    psi_true, c0_true = rng.uniform(-0.05, 0.0, n), rng.uniform(-0.9, 0.9, n)
    psi, c0 = psi_true + rng.normal(0, 0.005, n), c0_true + rng.normal(0, 0.2, n)
    trials = [{"participant_id": f"sim-{k:03d}", "trial": 1, "psi": psi[k], "psi_lo90": psi[k] - 0.01, "psi_hi90": psi[k] + 0.01,
               "c0": c0[k], "c0_lo90": c0[k] - 0.4, "c0_hi90": c0[k] + 0.4, "seed": seed, "psi_true": psi_true[k], "c0_true": c0_true[k]}
              for k in range(n)]  # fmt: skip
    pooled = [
        dict(
            zip(POOLED_COLUMNS, (psi[k], psi[k] - 0.01, psi[k] + 0.01, psi_true[k], c0[k], c0[k] - 0.4, c0[k] + 0.4, c0_true[k])), seed=seed
        )
        for k in range(n)
    ]
    cache.mkdir(exist_ok=True)
    (cache / f"seed-{seed:04d}.json").write_text(
        json.dumps(
            {
                "seed": seed,
                "population": population,
                "temperature": FitSettings().temperature if temperature is None else temperature,
                "seconds": 1.0,
                "trials": trials,
                "pooled": pooled,
            }
        )
    )


def test_cached_seeds_are_read_back_and_pooled_over_seeds(tmp_path: Path) -> None:
    rng = np.random.default_rng(4)
    key = RECOVERY_POPULATION.model_dump(mode="json")
    for seed in (7, 8):
        _seed_file(tmp_path, seed, rng, key)
    result, table = recovery((7, 8), cache=tmp_path)  # nothing to simulate: both seeds are in the cache
    assert result["seeds"] == [7, 8] and result["participants"] == 60 and result["trials"] == 60
    assert set(result["pooled_per_seed"]) == {7, 8} and result["seconds_per_seed"] == {7: 1.0, 8: 1.0}
    rows = [json.loads((tmp_path / f"seed-{s:04d}.json").read_text())["pooled"] for s in (7, 8)]
    psi = np.array([r["psi"] for rs in rows for r in rs])
    truth = np.array([r["psi_true"] for rs in rows for r in rs])
    assert result["pooled_psi_corr"] == pytest.approx(np.corrcoef(psi, truth)[0, 1], abs=1e-3)
    assert result["pooled_psi_corr_low"] < result["pooled_psi_corr"] < result["pooled_psi_corr_high"]
    assert sorted(table["seed"].unique()) == [7, 8]


def test_a_cache_of_another_population_is_refused(tmp_path: Path) -> None:
    other = RECOVERY_POPULATION.model_copy(update={"psi": RECOVERY_POPULATION.psi.model_copy(update={"mean": -0.01})})
    _seed_file(tmp_path, 7, np.random.default_rng(1), other.model_dump(mode="json"))
    with pytest.raises(ValueError, match="another population"):
        recovery((7,), cache=tmp_path)


def test_a_cache_fitted_with_another_temperature_is_refused(tmp_path: Path) -> None:
    key = RECOVERY_POPULATION.model_dump(mode="json")
    _seed_file(tmp_path, 7, np.random.default_rng(1), key, temperature=FitSettings().temperature * 2)
    with pytest.raises(ValueError, match="temperature"):
        recovery((7,), cache=tmp_path)
