"""`make mutation`: mutmut over the model, the measures, the statistics and the store's writer.

Each group of modules runs in its own work folder (``.mutation/<group>``, symlinks to the
code and a pyproject.toml with that group's ``[tool.mutmut]``) against the fastest test
files that cover it, so a mutant of the writer never waits for the model's simulations
and a group's results do not depend on another's tests. mutmut then runs, for each
mutant, only the tests of its group that reach the mutated function.

    python tests/support/mutation.py run [GROUP ...]          # mutate and test (cached per group)
    python tests/support/mutation.py run GROUP NAME [NAME ...]  # (re-)run these mutants only
    python tests/support/mutation.py score                    # per-module shares and the total

A NAME is a mutant's name or a glob (``'model.participant.*'``); named mutants are run
again even if they have a result. MUTATION_NICE sets the nice level (default 15).

The last line of `score` is the share of mutants killed. A timeout counts as killed (the
mutant made a test hang, which fails the run); a mutant that no test runs counts as
survived. Survivors listed in tests/support/mutation_survivors.md, as equivalent or as not equivalent but
left on purpose (a row that says so), are counted as such beside the share, not taken
out of it; the rest are printed by name and counted as unexplained.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
WORK = ROOT / ".mutation"
GROUPS: dict[str, tuple[list[str], list[str]]] = {
    # group: (modules to mutate, the test files that cover them)
    "writer": (["app/store/writer.py"], ["tests/store/test_writer.py", "tests/store/test_store.py", "tests/store/test_storage_faults.py"]),
    "stats": (["experiments/analysis/stats.py"], ["tests/experiments/test_exp_stats.py"]),
    "measures": (
        ["experiments/data/measures.py", "experiments/data/navigation.py"],
        [
            "tests/experiments/test_exp_measures.py",
            "tests/experiments/test_exp_navigation.py",
            "tests/experiments/test_exp_tasks.py",
            "tests/experiments/test_exp_inclusion.py",
        ],
    ),
    "model": (["model/*"], ["tests/model", "tests/flow"]),
}
KILLED = {1, 3, 36, 24, -24, 152, 255, 37}  # mutmut's exit codes: killed, timeout, caught by type check
NOT_RUN = {None, 2, 34}  # not checked, interrupted, skipped


def _listed(doc: Path) -> tuple[set[str], set[str]]:
    """The mutant names in tests/support/mutation_survivors.md (backticked): those given as equivalent, and those
    in a row that says "not equivalent" (left on purpose, with its reason)."""
    if not doc.exists():
        return set(), set()
    text = doc.read_text()
    name = re.compile(r"`([\w.ǁ]+__mutmut_\d+)`")
    left = {m for line in text.splitlines() if line.startswith("|") and "not equivalent" in line for m in name.findall(line)}
    return set(name.findall(text)) - left, left


def _config(modules: list[str], tests: list[str]) -> str:
    text = (ROOT / "pyproject.toml").read_text()
    text = re.sub(r"\n\[tool\.mutmut\].*?(?=\n\[|\Z)", "\n", text, flags=re.S)
    q = lambda xs: "[" + ", ".join(json.dumps(x) for x in xs) + "]"  # noqa: E731
    return (
        text
        + f"""
[tool.mutmut]
source_paths = ["model", "experiments", "app"]
only_mutate = {q(modules)}
pytest_add_cli_args_test_selection = {q(tests)}
pytest_add_cli_args = ["-p", "no:cacheprovider", "-q", "-x"]
# Lines whose mutants cannot change a result: log messages and help texts.
do_not_mutate_patterns = ["log\\\\.(debug|info|warning|error|exception)\\\\(", "description="]
use_git_change_detection = false
"""
    )


def _link(at: Path, to: Path) -> None:
    # A cache copied from another checkout keeps links to that checkout's code and tests:
    # re-point them, or its mutants would be tested against someone else's files.
    if at.is_symlink() and at.resolve() != to.resolve():
        at.unlink()
    if not at.is_symlink():
        at.symlink_to(to)


def _interruptible() -> None:
    # Started in the background by a shell, a command inherits SIGINT ignored and Python
    # keeps it so: mutmut could then only be killed, losing the mutants in flight. With
    # SIGINT restored, `kill -INT` stops it as Ctrl-C does (it saves what has finished).
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def run(args: list[str], jobs: int) -> int:
    groups = [a for a in args if a in GROUPS]
    names = [a for a in args if a not in GROUPS]
    if names and len(groups) != 1:
        print("name exactly one group before the mutants' names", file=sys.stderr)
        return 2
    for name in groups or list(GROUPS):
        modules, tests = GROUPS[name]
        d = WORK / name
        d.mkdir(parents=True, exist_ok=True)
        for link in ("model", "experiments", "app", "tests", "static"):
            _link(d / link, ROOT / link)
        # mutmut copies only the source paths into mutants/, where the tests run; the
        # servers they start also serve the pages' static files.
        (d / "mutants").mkdir(exist_ok=True)
        _link(d / "mutants" / "static", ROOT / "static")
        # The tests run from mutmut's copy in mutants/tests, which it refreshes at each run
        # but never prunes: a test file since deleted or renamed would still be collected
        # (tests/model and tests/flow are selected as folders). Copy them afresh instead.
        shutil.rmtree(d / "mutants" / "tests", ignore_errors=True)
        (d / "pyproject.toml").write_text(_config(modules, tests))
        t0 = time.monotonic()
        env = {**os.environ, "HYPOTHESIS_PROFILE": "mutation"}
        nice = os.environ.get("MUTATION_NICE", "15")
        with open(WORK / f"{name}.log", "wb") as log:
            r = subprocess.run(["nice", "-n", nice, str(Path(sys.executable).with_name("mutmut")), "run", "--max-children", str(jobs), *names],
                               cwd=d, env=env, stdout=log, stderr=subprocess.STDOUT, preexec_fn=_interruptible)  # fmt: skip
        print(f"{name}: mutmut exited {r.returncode} after {time.monotonic() - t0:.0f} s (log: {WORK / name}.log)", flush=True)
        if r.returncode != 0:
            print((WORK / f"{name}.log").read_text(errors="replace")[-3000:])
            return r.returncode
    return 0


def score() -> int:
    per_module: dict[str, Counter[str]] = {}
    survivors: list[str] = []
    for meta in sorted(WORK.glob("*/mutants/**/*.py.meta")):
        try:
            data = json.loads(meta.read_text())
        except ValueError:  # being written by a run in progress
            continue
        group = meta.relative_to(WORK).parts[0]
        if group not in GROUPS:  # a folder kept aside by hand
            continue
        module = str(meta.relative_to(WORK / group / "mutants"))[: -len(".meta")]
        c = per_module.setdefault(module, Counter())
        for key, code in data.get("exit_code_by_key", {}).items():
            if code in NOT_RUN:
                c["not run"] += 1
            elif code in KILLED:
                c["killed"] += 1
            else:
                c["survived"] += 1
                survivors.append(key)
    if not per_module:
        print("no mutation results under .mutation/: run `make mutation`", file=sys.stderr)
        return 1
    doc = ROOT / "tests" / "support" / "mutation_survivors.md"
    listed, left = _listed(doc)
    for module, c in per_module.items():
        n = c["killed"] + c["survived"]
        if n or c["not run"]:
            share = f"{100 * c['killed'] / n:5.1f} %" if n else "  -  "
            print(f"{module:28s} {c['killed']:5d} of {n:5d} killed ({share})" + (f", {c['not run']} not run yet" if c["not run"] else ""))
    n_equivalent = sum(1 for s in survivors if s in listed)
    n_left = sum(1 for s in survivors if s in left)
    unexplained = [s for s in survivors if s not in listed and s not in left]
    for s in unexplained:
        print(f"survived: {s}")
    killed = sum(c["killed"] for c in per_module.values())
    total = killed + len(survivors)
    not_run = sum(c["not run"] for c in per_module.values())
    print(
        f"mutation score: {100 * killed / total if total else 0:.1f} % killed ({killed} of {total} run; "
        f"{len(survivors)} survivors: {n_equivalent} equivalent and {n_left} not equivalent "
        f"but left, each with its reason in tests/support/mutation_survivors.md; {len(unexplained)} unexplained"
        + (f"; {not_run} not run yet" if not_run else "")
        + ")"
    )
    return 0


if __name__ == "__main__":
    cmd, *rest = sys.argv[1:] or ["score"]
    if cmd == "run":
        sys.exit(run(rest, int(os.environ.get("MUTATION_JOBS", "2"))))
    sys.exit(score())
