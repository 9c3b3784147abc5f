"""The `# fmt: skip` markers and what each holds off: the lines `ruff format` would add without it.

    python tests/support/fmt_skips.py [--remove N] [PATH ...]

Lists every marker under PATH (default: the repository) with that count. A marker on an
inner line of a statement holds off nothing (the formatter only skips whole statements),
and one that keeps a layout up to five lines shorter than the formatter's is not worth
the exception: `--remove N` takes out (and lists) those whose statement the formatter
lays out in at most N more lines, measured again after each removal. `make format` runs
it with N = 5.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
RUFF = Path(sys.executable).parent / "ruff"
MARK = re.compile(r"[ \t]*# fmt: skip[ \t]*$")
SKIPPED = ("tests/support/vendor/", ".venv/", ".lock-venv/")


def formatted_lines(src: str, name: str) -> int:
    done = subprocess.run([str(RUFF), "format", "--stdin-filename", name, "-"], input=src, capture_output=True, text=True, cwd=REPO)
    if done.returncode:
        raise SystemExit(f"{name}: ruff format failed: {done.stderr.strip()}")
    return len(done.stdout.splitlines())


def markers(path: Path, remove: int | None) -> list[tuple[int, int, bool]]:
    """(line, lines the formatter would add, removed) for each marker of one file; rewrites it when some go."""
    name = str(path.relative_to(REPO))
    lines = path.read_text(encoding="utf-8").splitlines(keepends=True)
    out = []
    base = formatted_lines("".join(lines), name)
    for i, line in enumerate(lines):
        if not MARK.search(line.rstrip("\n")):
            continue
        without = lines[:i] + [MARK.sub("", line.rstrip("\n")) + "\n"] + lines[i + 1 :]
        added = formatted_lines("".join(without), name) - base
        gone = remove is not None and added <= remove
        if gone:
            lines, base = without, base + added
        out.append((i + 1, added, gone))
    if any(gone for _, _, gone in out):
        path.write_text("".join(lines), encoding="utf-8")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--remove", type=int, metavar="N", help="take out the markers that hold off at most N lines")
    ap.add_argument("paths", nargs="*", type=Path, default=[REPO])
    args = ap.parse_args()
    files = sorted({f.resolve() for p in args.paths for f in ([p] if p.is_file() else p.rglob("*.py"))})
    total = removed = 0
    for path in files:
        name = str(path.relative_to(REPO))
        if name.startswith(SKIPPED) or "# fmt: skip" not in path.read_text(encoding="utf-8"):
            continue
        for line, added, gone in markers(path, args.remove):
            total, removed = total + 1, removed + gone
            if args.remove is None or gone:
                print(f"{name}:{line}: {'removed, ' if gone else ''}+{added} lines without it")
    print(f"{total} markers, {removed} removed", file=sys.stderr)


if __name__ == "__main__":
    main()
