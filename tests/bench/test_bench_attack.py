"""`hai bench attack`, short: the study link flooded by bots, and the kinds it refuses.

Whether the walkers miss ≤ 2 ticks is the benchmark's own figure on a quiet machine
(docs/RELIABILITY.md), not a unit test's on a shared one; here: the bots really mint
participants through the link, every one of them leaves memory again, and no row is lost.
"""

from __future__ import annotations

import json
import subprocess

import pytest

from hai_server import HAI, REPO


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_bench_attack_link_flood_mints_participants_and_evicts_every_one() -> None:
    r = subprocess.run(
        [*HAI, "bench", "attack", "--kind", "link-flood", "--seconds", "4", "--settle", "10", "--json"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=550,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["attack"]["minted"] > 0 and out["attack"]["sockets"] == out["attack"]["minted"], out["attack"]
    # Every minted participant left memory once idle; the three walkers stay loaded.
    assert out["sessions"]["evicted"] == out["attack"]["minted"] and out["sessions"]["loaded_after"] == 3, out["sessions"]
    assert out["lost_rows"] == 0 and out["integrity_check"] == "ok", out
    assert out["server_env"] == {"HAI_IDLE_EVICT_SECONDS": "5.0"}
    assert "missed ticks per walker" in r.stderr


def test_bench_attack_refuses_an_unknown_kind_with_the_list() -> None:
    r = subprocess.run([*HAI, "bench", "attack", "--kind", "teapot"], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert r.returncode != 0
    assert "--kind must be one of" in r.stdout + r.stderr and "link-flood" in r.stdout + r.stderr
