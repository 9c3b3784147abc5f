"""The layout keeps its promises (docs/ARCHITECTURE.md): no import cycle, imports only downward,
a pure flow, small files, and tests that do not lean on the benchmarks.

Read from the source with `ast` (tests/support/import_graph.py); nothing is imported.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

from import_graph import REPO, cycles, graph, unit_graph, unit_of

MAX_LINES = 450
G = graph()
UNITS = unit_graph(G)

# Which parts may import which (besides model/, experiments/, app.settings, app.schemas).
ALLOWED = {
    "app.flow": set(),
    "app.store": {"app.flow"},
    "app.live": {"app.flow", "app.store"},
    "app.replay": {"app.live"},
    "app.web": {"app.flow", "app.store", "app.live", "app.replay"},
    "app.cli": {"app.flow", "app.store", "app.web", "app.bench", "app.replay"},
    "app.bench": {"app.store", "app.chromium", "app.live"},  # app.live: the wire protocol the simulated pages speak
}
# app.i18n: the participant texts (data only); app.text: the free-text rule; app.questionnaire_schema: records app.schemas re-exports;
# app.scene: the drawn field and the kinematics (data only)
FOUNDATION = {"model", "experiments", "app.settings", "app.schemas", "app.i18n", "app.text", "app.questionnaire_schema", "app.scene"}
# The flow decides without touching the world: none of these may be imported there.
IMPURE = (
    "asyncio",
    "threading",
    "socket",
    "sqlite3",
    "sqlalchemy",
    "starlette",
    "fastapi",
    "websockets",
    "viser",
    "uvicorn",
    "httpx",
    "subprocess",
)


def test_no_import_cycle_between_modules_or_between_parts() -> None:
    assert cycles(G) == []
    assert cycles(UNITS) == []


def test_the_cycle_finder_sees_a_cycle_hidden_by_a_lazy_import(tmp_path: Path) -> None:
    pkg = tmp_path / "app"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from app.b import f\n")
    (pkg / "b.py").write_text("def f():\n    from app.a import g\n")
    (pkg / "c.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from app.a import g\n")
    assert cycles(graph(("app",), tmp_path)) == [["app.a", "app.b"]]


def test_model_imports_nothing_of_ours_and_experiments_only_model() -> None:
    for m, deps in G.items():
        if m.startswith("model"):
            assert {unit_of(d) for d in deps} <= {"model"}, m
        if m.startswith("experiments"):
            assert {unit_of(d) for d in deps} <= {"model", "experiments"}, m


# experiments/ by concern (docs/ARCHITECTURE.md): each subpackage imports only those before it.
EXPERIMENTS = ("data", "analysis", "simulation", "fitting")


def test_each_module_of_experiments_is_in_its_concern_and_imports_only_the_concerns_before_it() -> None:
    root = REPO / "experiments"
    assert sorted(p.name for p in root.iterdir() if (p / "__init__.py").exists()) == sorted(EXPERIMENTS)
    assert [p.name for p in root.glob("*.py")] == ["__init__.py"]
    for m, deps in G.items():
        if m.startswith("experiments."):
            mine = EXPERIMENTS.index(m.split(".")[1])
            upward = sorted(d for d in deps if d.startswith("experiments.") and EXPERIMENTS.index(d.split(".")[1]) > mine)
            assert not upward, (m, upward)


def test_each_part_imports_only_the_parts_below_it() -> None:
    for unit, deps in UNITS.items():
        if unit in ALLOWED:
            assert deps - FOUNDATION <= ALLOWED[unit], (unit, sorted(deps - FOUNDATION - ALLOWED[unit]))
    assert UNITS["app.settings"] <= {"model", "app.schemas"} and UNITS["app.schemas"] <= {
        "model",
        "experiments",
        "app.text",
        "app.questionnaire_schema",
    }
    assert UNITS["app.questionnaire_schema"] <= {"app.text"}
    assert UNITS.get("app.i18n", set()) == set() and UNITS.get("app.text", set()) == set()
    importers_of_bench = {u for u, deps in UNITS.items() if "app.bench" in deps}
    assert importers_of_bench <= {"app.cli"}


def test_the_flow_is_pure() -> None:
    for path in (REPO / "app" / "flow").glob("*.py"):
        tree = ast.parse(path.read_text())
        names = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        names |= {n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
        bad = {n for n in names if n.split(".")[0] in IMPURE}
        assert not bad, (path.name, bad)
        assert "open(" not in path.read_text(), path.name


def _project_files() -> list[Path]:
    files = [p for d in ("app", "model", "experiments", "tests") for p in (REPO / d).rglob("*.py")]
    return files + sorted((REPO / "static").glob("*.js"))


@pytest.mark.parametrize("path", _project_files(), ids=lambda p: str(p.relative_to(REPO)))
def test_no_file_is_over_450_lines(path: Path) -> None:
    n = len(path.read_text(encoding="utf-8").splitlines())
    assert n <= MAX_LINES, f"{path.relative_to(REPO)} has {n} lines"


def test_every_package_of_app_and_experiments_has_a_small_face() -> None:
    for pkg in ("app/flow", "app/live", "app/store", "app/web", "app/cli", "app/bench", *(f"experiments/{s}" for s in EXPERIMENTS)):
        init = REPO / pkg / "__init__.py"
        tree = ast.parse(init.read_text())
        assert ast.get_docstring(tree), f"{pkg}/__init__.py says what the package is"
        defs = [n for n in tree.body if isinstance(n, (ast.FunctionDef, ast.ClassDef, ast.AsyncFunctionDef))]
        assert not defs, f"{pkg}/__init__.py only names the package's public parts"


def _test_imports() -> dict[str, set[str]]:
    out = {}
    for p in (REPO / "tests").rglob("*.py"):
        tree = ast.parse(p.read_text())
        mods = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        mods |= {n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
        out[str(p.relative_to(REPO))] = mods
    return out


def test_tests_do_not_import_benchmark_code() -> None:
    for name, mods in _test_imports().items():
        assert not any(m == "app.bench" or m.startswith("app.bench.") for m in mods), name


def test_the_flows_tests_need_no_server_store_or_socket() -> None:
    for name, mods in _test_imports().items():
        if name.startswith("tests/flow/"):
            assert not any(m.split(".")[:2] in (["app", "live"], ["app", "store"], ["app", "web"]) for m in mods), name
            for fn in ast.walk(ast.parse((REPO / name).read_text())):
                if isinstance(fn, ast.FunctionDef) and fn.name.startswith("test_"):
                    assert not {a.arg for a in fn.args.args} & {"server", "start_server", "browser"}, (name, fn.name)


def test_tests_mirror_the_layout() -> None:
    for part in ("flow", "live", "store", "web", "bench"):
        assert list((REPO / "tests" / part).glob("test_*.py")), f"tests/{part}/ has tests of app/{part}/"


def test_the_server_starts_without_the_analysis_and_replay_stacks() -> None:
    # pandas and viser are for exports, analyses and recordings, which worker processes build
    # (app/web/heavy.py); imported by the server they cost every start a third of a second.
    code = "import sys, app.cli.main; from app.web import create_app; print(sorted(m for m in ('pandas', 'viser', 'scipy', 'matplotlib') if m in sys.modules))"
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip() == "[]", f"the server's imports load {r.stdout.strip()}"
