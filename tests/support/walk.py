"""The key-press walk, traced: which of our files one key press passes through, in order.

A real server (`create_app` under uvicorn, in a thread of this process, a real SQLite file)
and a scripted page (it answers the clock probes and reports what it drew at every tick,
as static/client/participant.js does) in a running trial. While the page presses W, a
profiler (`threading.setprofile`) records every call into a function of ours (app/,
experiments/, model/) with the stack of our frames under it. The walk is then cut from
the record, in the order it happened:

1. the key message: `keysocket._handle` of the `keys` message (and its validation before it);
2. the next tick: the session's loop (`LiveSession.run`) up to and through `LiveSession.tick`;
3. the view: the task that sends that tick's `state` to the page;
4. the page's report of what it drew at that tick (`_handle` of the `drawn` message);
5. the commit of that tick's row (the writer thread's `_take` and `_commit`).

Counting: a step is a call from one of our files into another; the same call (same
caller function, same callee function) made again (a loop, a second row) is one step.
Each part also begins with a step into the file where it starts (from the page, the
loop's timer or the writer's thread). The files a step enters are the files entered; a
step into a file the walk has entered before is a return to a file already left (a caller
continuing after its callee has returned is not a step). `model/` is one node: the
paper's model, a pure library entered through `PhaseRun.step` and `move_avatar`, whose
inside (the robot's estimate and choice) is the model's structure, not the server's; the
model files it runs are listed apart. The page's side cannot be profiled from here: it is
`PAGE_START` (the keydown and the page's own view) and `PAGE_END` (the state drawn),
read from static/client/ and counted with the rest.

    .venv/bin/python tests/support/walk.py     # prints the walk and its count
"""

from __future__ import annotations

import dis
import json
import os
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import CodeType, FrameType
from typing import Any

REPO = Path(__file__).resolve().parents[2]
OURS = tuple(str(REPO / d) + os.sep for d in ("app", "experiments", "model"))

#: The page's part, by reading static/client/: the keydown and the page's own view of it
#: (kinematics.js `integrate`) before the message; the `state` back in participant.js after.
PAGE_START = ("static/client/participant.js", "static/client/kinematics.js")
PAGE_END = ("static/client/participant.js",)


_FILES: dict[str, str | None] = {}


def ours(path: str) -> str | None:
    """The file's path in the repository if it is ours, else None (cached: called on every call)."""
    rel = _FILES.get(path, "?")
    if rel == "?":
        real = os.path.realpath(path)
        rel = _FILES[path] = real[len(str(REPO)) + 1 :] if real.startswith(OURS) else None
    return rel


_ENTRY: dict[CodeType, int] = {}


def _entry(code: CodeType) -> int:
    """Where a fresh call of `code` starts (its first RESUME); a resumed coroutine is elsewhere."""
    at = _ENTRY.get(code)
    if at is None:
        at = _ENTRY[code] = next(i.offset for i in dis.get_instructions(code) if i.opname == "RESUME")
    return at


def node(rel: str) -> str:
    return "model/" if rel.startswith("model/") else rel


@dataclass
class Call:
    seq: int
    thread: int
    stack: tuple[tuple[str, str], ...]  # our frames, outermost first, the callee last: (file, function)
    root: int  # id of the outermost frame of ours (a task's coroutine, a thread's loop)
    extra: Any = None


@dataclass
class Recorder:
    on: bool = False
    calls: list[Call] = field(default_factory=list)
    _seq: int = 0

    def __call__(self, frame: FrameType, event: str, arg: Any) -> None:
        if not self.on or event != "call":
            return
        rel = ours(frame.f_code.co_filename)
        if rel is None or frame.f_lasti != _entry(frame.f_code):
            return  # not ours, or a coroutine resumed (not a call)
        stack: list[tuple[str, str]] = []
        root = frame
        f: FrameType | None = frame
        while f is not None:
            r = ours(f.f_code.co_filename)
            if r is not None:
                stack.append((node(r), f.f_code.co_name))
                root = f
            f = f.f_back
        name = frame.f_code.co_name
        extra: Any = None
        if stack[0][0] == "model/":
            extra = rel
        elif name == "_handle":
            m = frame.f_locals.get("m")
            extra = (type(m).__name__, [r.tick for r in getattr(m, "reports", [])])
        elif name == "_send":
            msg = frame.f_locals.get("msg") or {}
            extra = (msg.get("type"), msg.get("tick"))
        elif name == "send_state":
            extra = frame.f_locals.get("tick")
        self._seq += 1
        self.calls.append(Call(self._seq, threading.get_ident(), tuple(reversed(stack)), id(root), extra))


def _trimmed(c: Call, start: tuple[str, str]) -> Call | None:
    """The call with its stack from `start` on (None if `start` is not under it)."""
    if start not in c.stack:
        return None
    return Call(c.seq, c.thread, c.stack[c.stack.index(start) :], c.root, c.extra)


def _groups(calls: list[Call], marker: tuple[str, str], start: tuple[str, str]) -> list[list[Call]]:
    """The calls under each call of `marker` (a synchronous function), with the calls under
    `start` since the previous one (what led up to it: the loop's wait, the writer's take)."""
    out: list[list[Call]] = []
    lead: list[Call] = []
    for raw in calls:
        c = _trimmed(raw, start)
        if c is None:
            continue
        if marker in c.stack:
            if c.stack[-1] == marker:
                out.append(lead + [c])
                lead = []
            elif out:
                out[-1].append(c)
        else:
            lead.append(c)
    return out


@dataclass
class Walk:
    parts: list[tuple[str, list[Call]]]
    steps: list[tuple[str, str]] = field(default_factory=list)  # (from, to) nodes
    calls: list[str] = field(default_factory=list)  # each step's call, "caller -> callee" functions
    model_files: set[str] = field(default_factory=set)

    def __post_init__(self) -> None:
        seen_edges: set[tuple[tuple[str, str], tuple[str, str]]] = set()
        prev = PAGE_START[0]
        for a, b in zip(PAGE_START, PAGE_START[1:]):
            self.steps.append((a, b))
            self.calls.append("keydown -> integrate (the page's own view)")
        prev = PAGE_START[-1]
        for part, calls in self.parts:
            first = True
            for c in calls:
                chain = c.stack if first else c.stack[-2:]
                if first:  # how the part is reached: from the page (a message) or from the loop itself
                    self.steps.append((prev, chain[0][0]))
                    self.calls.append(f"{part}: {chain[0][1]}")
                    first = False
                for (fa, na), (fb, nb) in zip(chain, chain[1:]):
                    if fa == fb or ((fa, na), (fb, nb)) in seen_edges:
                        continue
                    seen_edges.add(((fa, na), (fb, nb)))
                    self.steps.append((fa, fb))
                    self.calls.append(f"{na} -> {nb}")
            prev = calls[0].stack[0][0] if calls else prev
        self.steps.append((prev, PAGE_END[0]))
        self.calls.append("the state drawn (onState)")

    @property
    def visits(self) -> list[str]:
        return [PAGE_START[0], *(b for _, b in self.steps)]

    @property
    def files(self) -> list[str]:
        return list(dict.fromkeys(self.visits))

    @property
    def returns(self) -> int:
        return len(self.visits) - len(self.files)

    def report(self) -> str:
        lines = []
        seen: set[str] = set()
        for v, call in zip(self.visits, ["keydown", *self.calls]):
            mark = " (return)" if v in seen else ""
            seen.add(v)
            lines.append(f"  {v + mark:45} {call}")
        lines.append(f"files entered: {len(self.files)}, returns to a file already left: {self.returns}")
        lines.append(f"model/ (one node) ran: {', '.join(sorted(self.model_files))}")
        return "\n".join(lines)


class LateTick(Exception):
    """The tick after the key press missed whole periods (a loaded machine): not the usual walk."""


def trace(data_dir: Path, attempts: int = 3) -> Walk:
    """The walk of one key press on a server whose ticks keep time (tried again, in a fresh
    folder, if the traced tick came so late that it skipped periods)."""
    for i in range(attempts):
        try:
            return _trace(data_dir / str(i))
        except LateTick:
            if i == attempts - 1:
                raise
    raise AssertionError("unreachable")


def _trace(data_dir: Path) -> Walk:
    """Run a server and a scripted page, trace one key press, and cut its walk from the record."""
    from hai_wsclient import KeyClient
    from inproc_server import InProcessServer

    rec = Recorder()
    threading.setprofile(rec)  # the server's threads start below: uvicorn's loop and the writer
    try:
        srv = InProcessServer(data_dir, as_served=True).start()
    finally:
        threading.setprofile(None)  # type: ignore[arg-type]
    try:
        p = srv.add_participant("walk", "--no-familiarization", "--no-practice", "--conditions", "psi=0.005", "--seed", "1")
        page = KeyClient(srv.ws_url, p.path)
        page.wait_for(type="screen", screen="instructions")
        page.start()
        pressed_at: float | None = None
        end = time.monotonic() + 30
        while time.monotonic() < end:
            try:
                m = page.recv(timeout=0.5)
            except TimeoutError:
                continue
            if m["type"] == "clock":  # answered at once, as the page does
                page.send({"type": "clock", "server": m["server"], "now": page.now_ms()})
            elif m["type"] == "state" and m["tick"] is not None:
                x, y, yaw = m["pose"]
                report = {"seg": m["seg"], "tick": m["tick"], "pose": [x, y, yaw, yaw + m["face"]], "robot": m["robot"], "age": 0.0}
                page.send({"type": "drawn", "reports": [report]})
                if pressed_at is None and m["tick"] >= 29:
                    rec.on = True  # a tick early: the wait before the next tick is recorded from its start
                if pressed_at is None and m["tick"] >= 30:  # the clocks aligned, the trial under way
                    t = page.now_ms()
                    page.send({"type": "keys", "keys": "W", "t": t, "now": t, "seq": 1})
                    pressed_at = time.monotonic()
                elif pressed_at is not None and time.monotonic() - pressed_at > 1.5:  # its row committed
                    break
        rec.on = False
        page.conn.close()
    finally:
        srv.stop()
    return cut(rec.calls)


def cut(calls: list[Call]) -> Walk:
    keysocket = "app/live/keysocket.py"
    messages = _groups(calls, (keysocket, "_handle"), (keysocket, "_receive"))
    key = next(g for g in messages if _kind(g) == "KeysMessage")
    ticks = _groups(calls, ("app/live/session.py", "tick"), ("app/live/session.py", "run"))
    tick = next(g for g in ticks if _marker(g, "tick").seq > _marker(key, "_handle").seq)
    if any(c.stack[-1][1] == "skip_periods" for c in tick):
        raise LateTick()
    t0 = _marker(tick, "tick").seq
    n = next(c.extra for c in tick if c.stack[-1][1] == "send_state")
    view: list[Call] = []
    if not any(c.stack[-1][1] == "send_text_now" and ("app/live/session.py", "send_state") in c.stack for c in tick):
        # The socket was not writable at once: the state went in a task of its own.
        sends = [c for c in calls if c.stack[0][1] == "_send"]
        first = next(c for c in sends if c.seq > t0 and c.stack[-1][1] == "_send" and c.extra[0] == "state")
        view = [c for c in sends if c.root == first.root and c.seq >= first.seq]
    drawn = next(g for g in messages if _kind(g) == "DrawnMessage" and n in _marker(g, "_handle").extra[1])
    commits = _groups(calls, ("app/store/writer.py", "_commit"), ("app/store/writer.py", "_run"))
    commit = next(g for g in commits if _marker(g, "_commit").seq > _marker(drawn, "_handle").seq)
    parts = [("key message", key), ("tick", tick), ("view", view), ("drawn report", drawn), ("commit", commit)]
    w = Walk([(name, g) for name, g in parts if g])
    w.model_files = {str(c.extra) for _, g in w.parts for c in g if c.stack[-1][0] == "model/"}
    return w


def _marker(g: list[Call], fn: str) -> Call:
    return next(c for c in g if c.stack[-1][1] == fn)


def _kind(g: list[Call]) -> str:
    extra = _marker(g, "_handle").extra
    return str(extra[0]) if extra else ""


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).parent))
    sys.path.insert(0, str(REPO))
    with tempfile.TemporaryDirectory() as d:
        walk = trace(Path(d) / "data")
    if "--json" in sys.argv:
        print(json.dumps({"files": walk.files, "returns": walk.returns, "steps": walk.steps}))
    else:
        for name, g in walk.parts:
            print(f"{name}: {len(g)} calls of ours")
        print(walk.report())
