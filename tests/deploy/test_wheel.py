"""The package works installed: the sdist and the wheel built from it (once per run), the
wheel installed into a fresh venv outside the checkout, and that install's `hai serve`
serves every page and every file of static/, exports, and, once the `analysis` extra is
added, analyses. Before the extra, `hai analyze` names it.

The wheel's dependencies are not installed again (pip unpacking ~100 distributions took
minutes): the fresh venv sees exactly the distributions the built wheel's own metadata asks
for, transitively, each checked against its version range, linked from the test venv
(`_link_requirements`). A dependency the code imports but the wheel does not declare is
therefore missing there, as in a real install; the `analysis` extra's come only when it is
"installed".
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tarfile
import time
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass
from importlib.metadata import Distribution, PackageNotFoundError, distribution
from pathlib import Path

import httpx
import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

from hai_server import ServerProcess
from hai_wsclient import KeyClient

# The build and the analysis (PyMC) take a minute or two on a busy machine.
pytestmark = [pytest.mark.slow, pytest.mark.timeout(1200)]
ROOT = Path(__file__).resolve().parents[2]
STATIC = ROOT / "static"


@dataclass
class Install:
    wheel: Path
    sdist: Path
    venv: Path
    work: Path  # a folder outside the checkout, where the installed commands run

    def bin(self, name: str) -> str:
        return str(self.venv / "bin" / name)

    @property
    def env(self) -> dict[str, str]:
        # The install's own .pyc are written as its modules are first imported (pip was told not to).
        return {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}

    def run(self, *args: str, timeout: float = 600) -> subprocess.CompletedProcess[str]:
        return subprocess.run(list(args), cwd=self.work, capture_output=True, text=True, timeout=timeout, env=self.env)

    def requirements(self) -> list[str]:
        """The wheel's own Requires-Dist lines (what pip would install with it)."""
        meta = next(n for n in zipfile.ZipFile(self.wheel).namelist() if n.endswith(".dist-info/METADATA"))
        lines = zipfile.ZipFile(self.wheel).read(meta).decode().splitlines()
        return [line.split(":", 1)[1].strip() for line in lines if line.startswith("Requires-Dist:")]

    def add(self, extra: str | None = None) -> None:
        """Make the wheel's dependencies (or those its `extra` adds) importable in the venv."""
        site = next((self.venv / "lib").glob("python3.*/site-packages"))
        core = _closure(self.requirements(), "")
        dists = core if extra is None else {k: d for k, d in _closure(self.requirements(), extra).items() if k not in core}
        _link_requirements(dists, self.venv / f"deps-{extra or 'core'}", site / f"deps-{extra or 'core'}.pth")


def _closure(requirements: list[str], extra: str) -> dict[str, Distribution]:
    """The test venv's distributions that `requirements` need (with `extra` asked of the
    first level), transitively; each installed version must be in its requirement's range."""
    out: dict[str, Distribution] = {}
    seen: set[tuple[str, frozenset[str]]] = set()
    todo = [(Requirement(r), {extra}) for r in requirements]
    while todo:
        req, extras = todo.pop()
        if req.marker is not None and not any(req.marker.evaluate({"extra": e}) for e in extras):
            continue
        name = canonicalize_name(req.name)
        try:
            dist = distribution(name)
        except PackageNotFoundError:
            raise AssertionError(f"the wheel needs {req}, which the test venv (requirements.lock) lacks") from None
        assert req.specifier.contains(dist.version, prereleases=True), f"the wheel needs {req}, the lock pins {dist.version}"
        if (name, frozenset(req.extras)) in seen:
            continue
        seen.add((name, frozenset(req.extras)))
        out[name] = dist
        todo += [(Requirement(r), set(req.extras) or {""}) for r in dist.requires or []]
    return out


def _link_requirements(dists: dict[str, Distribution], folder: Path, pth: Path) -> None:
    """Each distribution's top-level files (package, .dist-info, bundled libraries) linked
    into `folder`, which a .pth file puts on the venv's path after its own site-packages."""
    folder.mkdir()
    for dist in dists.values():
        for top in sorted({f.parts[0] for f in dist.files or () if f.parts[0] != ".."}):
            link = folder / top
            if not link.exists():
                link.symlink_to(Path(str(dist.locate_file(top))))
    pth.write_text(f"{folder}\n")


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Install:
    base = tmp_path_factory.mktemp("wheel")
    dist = base / "dist"
    # `python -m build` makes the sdist, then the wheel from the unpacked sdist: the wheel
    # proves the sdist carries everything too.
    r = subprocess.run([sys.executable, "-m", "build", "--outdir", str(dist), str(ROOT)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert "deprecat" not in (r.stdout + r.stderr).lower(), "the build warns about something deprecated"
    (wheel,), (sdist,) = dist.glob("*.whl"), dist.glob("*.tar.gz")
    work = base / "lab"
    work.mkdir()
    r = subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(base / "venv")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    inst = Install(wheel, sdist, base / "venv", work)
    # pip installs the wheel itself (its files, its `hai` command); the dependencies are linked.
    r = inst.run(sys.executable, "-m", "pip", "--python", inst.bin("python"), "install", "-q", "--no-compile", "--no-deps", str(wheel))
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    inst.add()  # the server alone, without the analysis extra
    return inst


def _static_files() -> list[str]:
    return sorted(str(p.relative_to(STATIC)) for p in STATIC.rglob("*") if p.is_file())


def test_the_wheel_and_the_sdist_carry_static_the_templates_and_the_questionnaire(installed: Install) -> None:
    names = set(zipfile.ZipFile(installed.wheel).namelist())
    templates = sorted(p.name for p in (ROOT / "app" / "web" / "templates").iterdir())
    assert {f"app/static/{f}" for f in _static_files()} <= names  # static/ whole, subfolders too
    assert {f"app/web/templates/{t}" for t in templates} <= names
    assert "app/questionnaire_default.json" in names and "experiments/data/instruments/paper.json" in names
    with tarfile.open(installed.sdist) as tar:
        top = tar.getnames()[0].split("/")[0]
        members = set(tar.getnames())
    assert {f"{top}/static/{f}" for f in _static_files()} <= members and f"{top}/LICENSE" in members


@pytest.fixture(scope="module")
def served(installed: Install) -> Iterator[ServerProcess]:
    srv = ServerProcess(installed.work / "data", hai=[installed.bin("hai")], cwd=installed.work)
    srv.env = {**installed.env, **{k: v for k, v in srv.env.items() if k.startswith("HAI_")}}
    srv.start(timeout=90)
    try:
        yield srv
    finally:
        srv.stop()


def test_the_installed_package_runs_from_its_venv_without_the_analysis_stack(installed: Install) -> None:
    r = installed.run(installed.bin("python"), "-c", "import app, importlib.util as u; print(app.__file__); print(u.find_spec('pymc'))")
    where, pymc = r.stdout.split()
    assert where.startswith(str(installed.venv)) and pymc == "None", r.stdout + r.stderr


def _links(html: str) -> set[str]:
    return set(re.findall(r'(?:src|href)="(/static/[^"?]+)', html))


def test_every_page_and_every_static_file_is_served_from_the_install(served: ServerProcess, installed: Install) -> None:
    srv = served
    auth = {"Authorization": f"Bearer {srv.admin_token}"}
    p = srv.add_participant("wheel-1", "--no-familiarization", "--no-practice", "--conditions", "psi=0.5")
    with KeyClient(srv.ws_url, p.path) as c:  # a trial with rows, for the replay and the export
        c.wait_for(type="screen", screen="instructions")
        c.start()
        c.wait_for(type="screen", screen="running")
        c.keys("W")
        deadline = time.monotonic() + 30
        while srv.query("SELECT count(*) FROM samples WHERE participant_id = ?", (p.id,))[0][0] < 20:
            assert time.monotonic() < deadline, "no rows from the installed server"
            time.sleep(0.2)
        assert httpx.post(f"{srv.base_url}/admin/api/participants/{p.id}/abort-trial", headers=auth).json()["aborted"] is True
        q = c.wait_for(type="screen", screen="questionnaire")
    study = srv.cli("study", "add", "wheel-study", "--data", str(srv.data_dir)).stdout.strip().splitlines()[-1]
    arrival = httpx.get(study + "?PROLIFIC_PID=wheel-pp-1", follow_redirects=False)
    assert arrival.status_code == 303
    consent_path = arrival.headers["location"]
    other = srv.add_participant("wheel-2")
    pages = {
        "participant page": (p.path.replace(p.token, other.token), {}),
        "study link's consent page": (consent_path, {}),
        "questionnaire": (q["url"], {}),
        "experimenter start": ("/admin", auth),
        "log-in": ("/admin/login", {}),
        "participant list entry": (f"/admin/participants/{p.id}", auth),
        "new participant": ("/admin/participants/new", auth),
        "monitor": (f"/admin/monitor/{p.id}", auth),
        "questionnaire settings": ("/admin/questionnaire", auth),
        "export": ("/admin/export", auth),
        "studies": ("/admin/studies", auth),
        "new study": ("/admin/studies/new", auth),
        "replay": (f"/admin/participants/{p.id}/replay/1", auth),
    }
    used: set[str] = set()
    for name, (path, headers) in pages.items():
        r = httpx.get(srv.base_url + path, headers=headers, timeout=30)
        assert r.status_code == 200 and "text/html" in r.headers["content-type"], f"{name} {path}: {r.status_code} {r.text[:300]}"
        used |= _links(r.text)
    assert used, "no page links a static file"
    files = _static_files()
    assert {u.removeprefix("/static/") for u in used} <= set(files), "a page links a file static/ does not have"
    for rel in files:
        r = httpx.get(f"{srv.base_url}/static/{rel}", timeout=30)
        assert r.status_code == 200 and r.content == (STATIC / rel).read_bytes(), rel
    r = httpx.post(
        srv.base_url + q["url"],
        data={"safety": "5", "likeability": "6", "in_my_way": "2", "understood_me": "4", "comments": "x"},
        follow_redirects=False,
    )
    assert r.status_code == 303 and "Thank you" in httpx.get(p.link).text
    out = installed.work / "export"
    srv.cli("export", "--out", str(out), "--data", str(srv.data_dir))
    assert {"samples.csv", "datapackage.json", "codebook.csv", "meta.json"} <= {f.name for f in out.iterdir()}
    assert "wheel-1" in (out / "samples.csv").read_text(encoding="utf-8")


def test_hai_analyze_names_the_extra_then_analyses_once_it_is_installed(installed: Install) -> None:
    sim = installed.work / "simulated"
    r = installed.run(installed.bin("hai"), "simulate", "experiment", "--out", str(sim), "--conditions", "RW,psi=0.5",
                      "--trials-per-condition", "2,2", "--participants", "2", "--seed", "2")  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    args = (installed.bin("hai"), "analyze", str(sim), "--out", str(installed.work / "analysis"), "--chains", "1", "--iter", "200",
            "--warmup", "100", "--no-progress")  # fmt: skip
    missing = installed.run(*args)
    assert missing.returncode == 2 and "pip install 'hai-consideration[analysis]'" in missing.stderr, missing.stderr[-2000:]
    assert not (installed.work / "analysis").exists()
    installed.add("analysis")
    done = installed.run(*args)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "a_void:" in done.stdout and (installed.work / "analysis" / "report.html").is_file()
