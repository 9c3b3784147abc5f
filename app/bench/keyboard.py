"""`hai bench estimate --server`: the robot's estimate of a participant driving real keys.

One simulated page (app/bench/walker.py's `Walker`: held on/off keys over the server's key
websocket, as a keyboard does) does model-robot trials on a real `hai serve`; the
server's own logged `est_a` / `est_c` are measured (experiments/simulation/stability.py). The same
logged participant poses are then re-run (`hai resimulate`'s engine) with the robot's h
switched to the other variants: the robot's estimate of that very motion under each h.
The re-run is open loop (the page does not react to the re-run robot), so it compares h
on the same input, not two closed-loop trials.
"""

from __future__ import annotations

import asyncio
import random
import time
from pathlib import Path
from typing import Any

import pandas as pd

from app.bench.harness import BenchServer
from app.bench.walker import Ctx, Eyes, Walker, walker
from experiments.simulation.stability import stability

CONDITIONS = "psi=0.001,psi=0.005,psi=0.01"


async def _drive(srv: BenchServer, minutes: float, seed: int) -> None:
    import httpx

    from app.settings import Settings

    fld = Settings(data=srv.dir / "data").field
    pid = "kbd-0"
    path = srv.add(pid, conditions=CONDITIONS, familiarization=False)
    w = Walker(slot=0, pid=pid, path=path, rng=random.Random(seed), pids=[pid])
    eyes = Eyes(srv.store.settings.db_path)
    eyes.start()
    stop = asyncio.Event()
    async with httpx.AsyncClient(timeout=30) as http:
        ctx = Ctx(srv, eyes, stop, srv.base.replace("http://", "ws://"), fld, http)
        ready = asyncio.Event()
        task = asyncio.create_task(walker(w, ctx, ready))
        await asyncio.sleep(minutes * 60.0)
        stop.set()
        await asyncio.wait_for(asyncio.gather(task, return_exceptions=True), 60)
    eyes.stop.set()
    eyes.join(5)
    await asyncio.sleep(max(0.6, 2 * srv.store.settings.commit_interval))


def run_keyboard_trial(minutes: float = 3.0, seed: int = 1, methods: tuple[str, ...] = ("one-step", "window", "held")) -> dict[str, Any]:
    """Drive the page for `minutes`; the server's logged measures and each h's re-run on the same poses."""
    from experiments.simulation.resimulate import resimulate
    from experiments.simulation.simulate import estimator_options

    srv = BenchServer()
    t0 = time.perf_counter()
    try:
        asyncio.run(_drive(srv, minutes, seed))
        folder = Path(srv.dir) / "export"
        srv.store.export(folder)
        samples = pd.read_csv(folder / "samples.csv")
        trials = pd.read_csv(folder / "trials.csv")
        import json

        config = json.loads((folder / "meta.json").read_text())["config"]
    finally:
        srv.close()
    logged_method = str(((config.get("robot") or {}).get("estimator") or {}).get("method", "?"))
    rows = samples[(samples["phase"] == "trial") & samples["est_a"].notna()]
    out: dict[str, Any] = {
        "minutes_driven": minutes,
        "seconds": round(time.perf_counter() - t0, 1),
        "logged_method": logged_method,
        "logged": stability(rows),
        "rerun": {},
    }
    robot = dict(config.get("robot") or {})
    for method in methods:
        cfg = {**config, "robot": {**robot, "estimator": estimator_options(method)["estimator"].model_dump(mode="json")}}
        checks = resimulate(samples, trials, cfg, keep_records=True)
        est = []
        for check in checks:
            for rec in check.records:
                if rec.robot_est is not None:
                    est.append(
                        {"participant_id": check.participant_id, "trial": check.trial, "est_c": rec.robot_est[0], "est_a": rec.robot_est[1]}
                    )
        frame = pd.DataFrame(est, columns=["participant_id", "trial", "est_c", "est_a"])
        out["rerun"][method] = stability(frame) if len(frame) else {}
        if method == logged_method:
            out["rerun_matches_log"] = all(c.matches for c in checks)
    return out
