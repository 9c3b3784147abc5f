"""`hai replay --viser` writes viser's scene recording of a simulated trial: decoded, it holds
the participant's scene (field, poles, robot), the robot and the camera (or the avatar) moving
at the logged times, the target turning red, and lasts as long as the trial."""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path
from typing import Any

import msgspec
import pytest
import viser
import zstandard
from typer.testing import CliRunner

from app.cli.main import app
from app.scene import RED
from experiments.data.export import read_export


def decode(data: bytes) -> dict[str, Any]:
    """The inverse of viser's StateSerializer.serialize (viser/infra/_infra.py): an 8-byte
    size, then zstd of [8-byte msgpack length, msgpack, aligned binary buffers]."""
    size = int.from_bytes(data[:8], "little")
    inner = zstandard.ZstdDecompressor().decompress(data[8:], max_output_size=size)
    n = int.from_bytes(inner[:8], "little")
    return msgspec.msgpack.decode(inner[8 : 8 + n])


@pytest.fixture
def export(one_trial_export: Path) -> Path:
    """The suite's shared simulated trial (tests/conftest.py), read only."""
    return one_trial_export


def _replay(export: Path, html: Path, recording: Path, view: str) -> Any:
    """`hai replay` of sim-001's first trial with a viser recording of one view."""
    args = [
        "replay",
        str(export),
        "--participant",
        "sim-001",
        "--trial",
        "1",
        "--out",
        str(html),
        "--viser",
        str(recording),
        "--view",
        view,
    ]
    return CliRunner().invoke(app, args)


def _write(export: Path, tmp: Path, view: str) -> dict[str, Any]:
    out = tmp / f"{view}.viser"
    r = _replay(export, tmp / "r.html", out, view)
    assert r.exit_code == 0, r.output
    assert f"wrote {out} (viser scene recording, {view}" in r.output
    return decode(out.read_bytes())


def _rows(export: Path) -> Any:
    s = read_export(export, require_trials=False).samples
    return s[(s["phase"] == "trial") & (s["trial"] == 1)].sort_values("tick")


def test_first_person_recording_moves_the_camera_and_the_robot_at_the_logged_times(export: Path, tmp_path: Path) -> None:
    rec = decode_and_check(export, tmp_path, "first-person")
    rows = _rows(export)
    msgs = rec["messages"]
    cams = [(t, m["position"]) for t, m in msgs if m["type"] == "SetCameraPositionMessage"]
    # One eye position per tick where the participant moved; each at its row's logged time, at eye height.
    t0 = float(rows["t"].iloc[0])
    logged = {round(float(t) - t0, 6): (float(x), float(y)) for t, x, y in rows[["t", "px", "py"]].itertuples(index=False)}
    assert len(cams) > 100
    for t, (x, y, z) in cams:
        assert round(t, 6) in logged, t
        lx, ly = logged[round(t, 6)]
        assert math.isclose(x, lx, abs_tol=1e-9) and math.isclose(y, ly, abs_tol=1e-9) and math.isclose(z, 1.6)
    assert not any(m["type"] == "CameraFrustumMessage" for _, m in msgs)  # no avatar in front of the eye


def test_top_down_recording_has_the_avatar_and_no_per_tick_camera(export: Path, tmp_path: Path) -> None:
    rec = decode_and_check(export, tmp_path, "top-down")
    msgs = rec["messages"]
    names = {m.get("name") for _, m in msgs}
    assert {"/hai/participant", "/hai/participant/body", "/hai/participant_view"} <= names
    assert all(t == 0.0 for t, m in msgs if m["type"] == "SetCameraPositionMessage")
    moves = [m["position"] for t, m in msgs if m["type"] == "SetPositionMessage" and m["name"] == "/hai/participant"]
    rows = _rows(export)
    assert len(moves) >= len(rows) // 2
    assert any(math.isclose(p[0], float(rows["px"].iloc[-1]), abs_tol=1e-9) for p in moves[-3:])


def decode_and_check(export: Path, tmp: Path, view: str) -> dict[str, Any]:
    """What both views share: the live view's scene, the robot moving, the target red, the duration."""
    rec = _write(export, tmp, view)
    rows = _rows(export)
    assert rec["viserVersion"] == viser.__version__
    span = float(rows["t"].iloc[-1] - rows["t"].iloc[0])
    assert math.isclose(rec["durationSeconds"], span + 0.05, abs_tol=1e-6)
    msgs = rec["messages"]
    times = [t for t, _ in msgs]
    assert times == sorted(times) and times[-1] <= rec["durationSeconds"]
    names = {m.get("name") for _, m in msgs}
    assert {"/hai/ground", "/hai/wall_n", "/hai/robot", "/hai/robot/body", "/hai/robot/head", "/hai/robot/object"} <= names
    assert {f"/hai/pole_{k}" for k in range(6)} <= names
    robot = [m["position"] for _, m in msgs if m["type"] == "SetPositionMessage" and m["name"] == "/hai/robot"]
    assert len({tuple(p) for p in robot}) > 50  # the robot moves
    # Each pole turns red (the live view's RED) when the log makes it the target.
    t0 = float(rows["t"].iloc[0])
    target_at = {round(float(t) - t0, 6): str(g) for t, g in rows[["t", "target"]].itertuples(index=False)}
    reds = [(t, m["name"]) for t, m in msgs if m["type"] == "SceneNodeUpdateMessage" and m["updates"].get("color") == list(RED)]
    assert len(reds) >= 2, Counter(m["type"] for _, m in msgs)
    for t, name in reds:
        if name.startswith("/hai/pole_"):
            assert target_at[round(t, 6)] == "pole:" + name.removeprefix("/hai/pole_"), (t, name)
    return rec


def test_an_unknown_view_is_a_clear_error(export: Path, tmp_path: Path) -> None:
    r = _replay(export, tmp_path / "r.html", tmp_path / "x.viser", "side")
    assert r.exit_code == 2 and "--view 'side': one of first-person, top-down" in r.output
    assert not (tmp_path / "x.viser").exists()
    r = CliRunner().invoke(
        app, ["replay", str(export), "--participant", "sim-001", "--trial", "1", "--out", str(tmp_path / "r.html"), "--view", "top-down"]
    )
    assert r.exit_code == 2 and "give --viser FILE.viser too" in r.output and not (tmp_path / "r.html").exists()
