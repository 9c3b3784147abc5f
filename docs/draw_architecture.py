"""Draw docs/architecture.svg: app/'s packages and what they import, from the code itself.

    .venv/bin/python docs/draw_architecture.py            # writes docs/architecture.svg

The import graph is read with `ast` by tests/support/import_graph.py (the same reader
tests/test_architecture.py holds the layout to). A part stands above every part it
imports; each box lists its modules with their lines.
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.patches import FancyArrowPatch, FancyBboxPatch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests" / "support"))
from import_graph import graph, module_name, source_files, unit_graph, unit_of  # noqa: E402

# Shared foundation modules of app/ are drawn as one box.
FOUNDATION = {"app.settings", "app.schemas", "app.chromium", "app"}
SAYS = {
    "app.cli": "hai: one module per command group",
    "app.bench": "hai bench: model, server, load",
    "app.web": "routes, pages, forms, access, headers",
    "app.replay": "a logged trial played again",
    "app.live": "time, sockets, views: carries out the flow",
    "app.store": "persistence only: tables, writer, CAS ops, export",
    "app.flow": "the protocol, pure: decides every move",
    "app (shared)": "settings and records",
    "experiments": "data format, analysis, simulation, fits",
    "model": "the paper's model, pure numpy",
}
COLOURS = {"app.flow": "#d9ead3", "model": "#d9ead3", "experiments": "#fce5cd", "app.store": "#cfe2f3", "app.live": "#fff2cc"}


def _box(unit: str) -> str:
    return "app (shared)" if unit in FOUNDATION else unit


def main(out: Path = REPO / "docs" / "architecture.svg") -> None:
    g = graph()
    edges: dict[str, set[str]] = {}
    for u, deps in unit_graph(g).items():
        edges.setdefault(_box(u), set()).update(_box(d) for d in deps if _box(d) != _box(u))
    lines: dict[str, list[tuple[str, int]]] = {}
    for p in source_files():
        m = module_name(p)
        n = len(p.read_text(encoding="utf-8").splitlines())
        box = _box(unit_of(m))
        label = m.split(".")[-1] if box.startswith("app.") else (p.name if box == "app (shared)" else m.removeprefix(box + "."))
        if n > 1 and p.name != "__init__.py":
            lines.setdefault(box, []).append((label, n))

    def floor(b: str, seen: tuple[str, ...] = ()) -> int:
        return 0 if not edges.get(b) else 1 + max(floor(d, seen + (b,)) for d in edges[b] if d not in seen)

    # Draw an arrow only where no longer path says the same; the box names its other imports.
    reach = {b: _reachable(b, edges) for b in edges}
    reduced = {a: {d for d in deps if not any(d in reach.get(o, set()) for o in deps - {d})} for a, deps in edges.items()}
    floors: dict[int, list[str]] = {}
    for b in sorted(lines):
        floors.setdefault(floor(b), []).append(b)
    W, H = 15.0, 2.05 * len(floors) + 0.4
    fig, ax = plt.subplots(figsize=(W, H))
    ax.set_xlim(0, W)
    ax.set_ylim(0, H)
    ax.axis("off")
    pos: dict[str, tuple[float, float, float, float]] = {}
    for f, boxes in floors.items():
        y = 0.3 + f * 2.05
        bw = min(6.6, (W - 0.6) / len(boxes) - 0.4)
        for i, b in enumerate(sorted(boxes)):
            x = (W - len(boxes) * (bw + 0.4) + 0.4) / 2 + i * (bw + 0.4)
            pos[b] = (x, y, bw, 1.45)
            ax.add_patch(
                FancyBboxPatch(
                    (x, y), bw, 1.45, boxstyle="round,pad=0.02,rounding_size=0.08", fc=COLOURS.get(b, "#eeeeee"), ec="#555555", lw=1.0
                )
            )
            total = sum(n for _, n in lines[b])
            ax.text(x + 0.12, y + 1.25, f"{b}/" if b.startswith("app.") else b, fontsize=11, weight="bold", va="top")
            ax.text(x + bw - 0.12, y + 1.25, f"{total} lines", fontsize=8, va="top", ha="right", color="#444444")
            ax.text(x + 0.12, y + 0.93, SAYS.get(b, ""), fontsize=8, va="top", style="italic", color="#333333")
            mods = sorted(lines[b], key=lambda t: -t[1])
            text = ", ".join(f"{name} {n}" for name, n in mods)
            ax.text(x + 0.12, y + 0.62, _wrap(text, int(bw * 14)), fontsize=7, va="top", family="monospace", color="#222222")
            also = sorted(edges.get(b, set()) - reduced.get(b, set()))
            if also:
                ax.text(x + 0.12, y + 0.1, "also imports " + ", ".join(also), fontsize=7, va="bottom", color="#666666")
    for a, deps in sorted(reduced.items()):
        for d in sorted(deps):
            if a not in pos or d not in pos:
                continue
            xa, ya, wa, _ = pos[a]
            xd, yd, wd, hd = pos[d]
            arrow = FancyArrowPatch(
                (xa + wa / 2, ya),
                (xd + wd / 2, yd + hd),
                arrowstyle="-|>",
                mutation_scale=10,
                color="#777777",
                lw=0.8,
                connectionstyle="arc3,rad=0.06",
                shrinkA=2,
                shrinkB=2,
            )
            ax.add_patch(arrow)
    ax.text(
        0.1,
        H - 0.1,
        "A box stands above every box it imports; an arrow points to what is imported where no longer path"
        " of arrows leads there too. No import runs upward.",
        fontsize=8,
        va="top",
        color="#444444",
    )
    plt.rcParams["svg.hashsalt"] = "hai-architecture"
    plt.rcParams["svg.fonttype"] = "none"
    fig.savefig(out, format="svg", bbox_inches="tight", metadata={"Date": None})
    print(out)


def _reachable(b: str, edges: dict[str, set[str]]) -> set[str]:
    seen: set[str] = set()
    todo = list(edges.get(b, ()))
    while todo:
        d = todo.pop()
        if d not in seen:
            seen.add(d)
            todo += edges.get(d, ())
    return seen


def _wrap(text: str, width: int) -> str:
    out, line = [], ""
    for word in text.split(", "):
        if line and len(line) + len(word) + 2 > width:
            out.append(line + ",")
            line = word
        else:
            line = f"{line}, {word}" if line else word
    out.append(line)
    return "\n".join(out)


if __name__ == "__main__":
    main()
