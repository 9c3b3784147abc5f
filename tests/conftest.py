"""Shared fixtures of the whole suite.

Hypothesis runs derandomized in CI so a red build is reproducible; locally it explores.
The server tests (tests/live, tests/web, tests/store, tests/bench) share these:

* ``server`` (session scope): one `hai serve` on free loopback ports with its own data
  folder and ``HAI_ADMIN_TOKEN`` (``server.admin_token``); ``server.base_url``,
  ``server.data_dir``; ``server.add_participant("P1", "--no-practice")`` runs the real
  CLI against the running server's data folder and returns ``.id``, ``.link``, ``.token``.
* ``start_server`` (function scope): a factory for tests that need their own server
  (kill -9, restart); every server it started is stopped afterwards.
* ``pg_cluster`` (session scope): a PostgreSQL cluster of our own (tests/support/pg_server.py);
  ``pg_url``: a fresh database on it. Without PostgreSQL installed these skip, except in
  CI (``CI=true``), where they fail: `make test` installs it.
* ``database`` (parametrised ``sqlite``/``postgres``): None for the default SQLite file or
  a fresh PostgreSQL URL; ``start_server`` passes it to every server it starts.
* ``one_trial_export`` (session scope): a simulated export of one trial (psi=0.01,
  participant ``sim-001``, seed 3), shared read-only by the tests that read one.
* ``browser`` (session scope): the headless Chromium through Playwright, found by
  app/chromium.py's lookup (as the Makefile finds it). Missing (or Playwright missing),
  the browser tests skip with the reason locally and fail in CI (tests/support/requires.py).

Helpers live in tests/support (on the path through pyproject's `pythonpath`).

Tiers (markers registered in pyproject.toml): ``fast`` is every test of the folders in
`FAST_TIER` that needs no server, browser or PostgreSQL and is not marked ``slow``;
`make test-fast` runs it (`-m fast`), `make test` runs it and then the rest
(tests/support/tiers.py), never a test twice.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from hypothesis import settings

import requires
from hai_server import CHROMIUM_ARGS, ServerProcess, niced_chromium
from pg_server import PgCluster, pg_bin

# No per-example deadline anywhere: speed is `hai bench`'s business, and on a loaded 2-core
# machine (a newcomer's `make test` beside another, or under mutmut's tracing) a 200 ms
# deadline flakes. CI also derandomizes; a local run explores new examples each time.
settings.register_profile("ci", derandomize=True, print_blob=True, deadline=None)
settings.register_profile("local", deadline=None)
settings.register_profile("mutation", derandomize=True, deadline=None)
settings.register_profile("explore", max_examples=1500, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci" if os.environ.get("CI") else "local"))


#: The flow, the model, the data format and the analysis: pure CPU, no wall-clock waits.
FAST_TIER = ("flow", "model", "experiments", "simulation", "replay")
#: A test that asks for one of these waits on a server, a browser or PostgreSQL: not fast.
SLOW_FIXTURES = {"server", "start_server", "browser", "pg_cluster", "pg_url", "database"}
TESTS = Path(__file__).resolve().parent


@pytest.hookimpl(wrapper=True)  # before every other plugin: `-m` selects by these markers, xdist groups by them
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> Iterator[None]:
    for item in items:
        path = Path(item.path).resolve()
        if (
            path.relative_to(TESTS).parts[0] in FAST_TIER
            and not SLOW_FIXTURES & set(getattr(item, "fixturenames", ()))
            and not any(item.get_closest_marker(m) for m in ("slow", "browser", "postgres"))
        ):
            item.add_marker(pytest.mark.fast)
    worker = os.environ.get("PYTEST_XDIST_WORKER")
    if worker and os.environ.get(GROUPS_ENV):
        groups = {item.nodeid: _xdist_group(item, str(Path(item.path).resolve().relative_to(TESTS))) for item in items}
        # The longest groups first, so that no worker is left with a long one at the end while
        # the others idle: by the last run's times (pytest's cache), else by the markers.
        cache = getattr(config, "cache", None)  # None under -p no:cacheprovider
        last = cache.get(DURATIONS_KEY, {}) if cache is not None else {}
        cost: dict[str, float] = {}
        for item in items:
            cost[groups[item.nodeid]] = cost.get(groups[item.nodeid], 0.0) + last.get(item.nodeid, _guess_seconds(item))
        first = {g: i for i, g in reversed(list(enumerate(groups[it.nodeid] for it in items)))}
        items.sort(key=lambda it: (-cost[groups[it.nodeid]], first[groups[it.nodeid]]))
        out = Path(os.environ[GROUPS_ENV]) / f"{worker}.json"
        out.with_suffix(".tmp").write_text(json.dumps(groups))
        out.with_suffix(".tmp").replace(out)
    yield


#: Where pytest-xdist's workers leave each test's group for the controller's scheduler.
#: (xdist's own `xdist_group` marker renames the test ids, which pytest 9 no longer allows.)
GROUPS_ENV = "HAI_TEST_XDIST_GROUPS"


#: pytest's cache key of each test's last duration (setup, call and teardown), for the order above.
DURATIONS_KEY = "hai/durations"
#: Playwright's default wait in every browser test (its own is 30 s).
PAGE_WAIT_MS = 120_000
#: The browser tests' display: a quarter of the pixel density (CSS sizes unchanged) and a
#: 20 Hz screen (the tick's rate; a slow laptop's frame rate, which the tests already allow
#: for). Software WebGL pays per pixel and per frame, and the servers under test in the
#: other workers need that CPU: over tests/web/test_participant_browser.py and
#: test_watch_browser.py the machine's busy CPU went from 87 s (half density, every frame)
#: to 68 s (a quarter) and 49 s (and 20 Hz); over `-m browser -n 2`, from 330 s to 294 s.
#: The page still draws every frame it is given.
#: The screenshots for the docs (HAI_SCREENSHOT_DIR) are taken at full density and rate.
SCREENSHOTS = bool(os.environ.get("HAI_SCREENSHOT_DIR"))
DEVICE_SCALE = 1.0 if SCREENSHOTS else 0.25
DISPLAY_20HZ = """(() => {
  const raf = window.requestAnimationFrame.bind(window), caf = window.cancelAnimationFrame.bind(window);
  const waiting = new Map();
  let next = 1, last = -1e9;
  window.requestAnimationFrame = (cb) => {
    const id = next++;
    const frame = (t) => {
      if (t === last || t - last >= 45) { waiting.delete(id); last = t; cb(t); } else waiting.set(id, raf(frame));
    };
    waiting.set(id, raf(frame));
    return id;
  };
  window.cancelAnimationFrame = (id) => { const r = waiting.get(id); if (r !== undefined) { caf(r); waiting.delete(id); } };
})();"""
_durations: dict[str, float] = {}


def _guess_seconds(item: pytest.Item) -> float:
    """A test's time when the cache has none (a fresh clone): browser and slow tests take seconds."""
    if any(item.get_closest_marker(m) for m in ("browser", "slow")):
        return 10.0
    return 0.2 if item.get_closest_marker("fast") else 2.0


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    if not os.environ.get("PYTEST_XDIST_WORKER"):  # the controller (or a plain run) hears every worker's reports
        _durations[report.nodeid] = _durations.get(report.nodeid, 0.0) + report.duration


def pytest_sessionfinish(session: pytest.Session) -> None:
    cache = getattr(session.config, "cache", None)
    if _durations and cache is not None and not os.environ.get("PYTEST_XDIST_WORKER"):
        cache.set(DURATIONS_KEY, {**cache.get(DURATIONS_KEY, {}), **_durations})


def pytest_configure(config: pytest.Config) -> None:
    if not os.environ.get("PYTEST_XDIST_WORKER") and getattr(config.option, "numprocesses", None):
        os.environ[GROUPS_ENV] = tempfile.mkdtemp(prefix="hai-xdist-groups-")  # the workers, started later, inherit it


def pytest_xdist_make_scheduler(config: pytest.Config, log: Any) -> Any:
    """Load scheduling by `_xdist_group`: each group's tests on one worker, in order."""
    from xdist.scheduler import LoadScopeScheduling

    config.option.loadscopereorder = False  # keep the order the workers collected: the longest groups first

    class ByGroup(LoadScopeScheduling):  # type: ignore[misc]
        groups: dict[str, str] = {}

        def _split_scope(self, nodeid: str) -> str:
            if not self.groups:  # every worker has collected (and written its file) before scheduling
                folder = Path(os.environ[GROUPS_ENV])
                self.groups.update(json.loads(next(folder.glob("*.json")).read_text()))
            return self.groups.get(nodeid, nodeid)

    return ByGroup(config, log)


def _xdist_group(item: pytest.Item, file: str) -> str:
    """Which tests pytest-xdist (tests/support/tiers.py) keeps on one worker.

    The browser tests run in two lanes, each on one worker, one test after the other (the
    participant's pages in tests/web; the replays and the benchmark elsewhere): more
    software-rendered Chromiums at once would take both cores from the servers whose ticks
    the tests count. The rest of the real-time tier goes by file (its tests share servers
    and module fixtures). A fast test goes wherever a worker is free, except that the tests sharing a
    module fixture (one `hai analyze` run) stay together, so it is made once, and the tests that
    read the small export share one worker, which keeps its analyses' compiled models.
    """
    if item.get_closest_marker("browser") or "browser" in getattr(item, "fixturenames", ()):
        return "browser-web" if file.startswith("web/") else "browser-other"
    if not item.get_closest_marker("fast"):
        return file
    if "small_export" in getattr(item, "fixturenames", ()):
        # `hai analyze` on the small export compiles its two Bayesian models (numba: ~12 s
        # each, not cached on disk); a worker keeps them for every later analysis of that
        # design (experiments/analysis/bayes.py, `_COMPILED`), so these tests share one worker.
        return "small_export"
    info = getattr(item, "_fixtureinfo", None)
    defs = info.name2fixturedefs.items() if info is not None else ()
    shared = sorted(name for name, d in defs if d and d[-1].scope in ("module", "class", "package"))
    return f"{file}::{','.join(shared)}" if shared else item.nodeid


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Iterator[None]:
    """In CI no test may skip: a skip (a missing browser, PostgreSQL, ...) becomes a failure with its reason.

    tests/support/requires.py fails such tests itself; this also catches a plain
    ``pytest.skip`` or ``skipif`` added later, so CI cannot pass with tests left out.
    """
    outcome = yield
    rep = outcome.get_result()
    if requires.in_ci() and rep.skipped and not hasattr(rep, "wasxfail"):
        reason = rep.longrepr[2] if isinstance(rep.longrepr, tuple) else str(rep.longrepr)
        rep.outcome = "failed"
        rep.longrepr = f"CI=true: a test may not skip in CI ({reason})"


@pytest.fixture(scope="session")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    srv = ServerProcess(tmp_path_factory.mktemp("hai-serve") / "data").start()
    try:
        yield srv
    finally:
        srv.stop()


@pytest.fixture(scope="session")
def pg_cluster() -> Iterator[PgCluster]:
    if pg_bin() is None:
        requires.missing("PostgreSQL (initdb under /usr/lib/postgresql/*/bin)", "`make postgres` installs it (apt-get install postgresql)")
    cluster = PgCluster().start()
    try:
        yield cluster
    finally:
        cluster.stop()


@pytest.fixture
def pg_url(pg_cluster: PgCluster) -> str:
    return pg_cluster.new_database()


@pytest.fixture(params=["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def database(request: pytest.FixtureRequest) -> str | None:
    """The back end a test runs on: None (SQLite under the data folder) or a PostgreSQL URL."""
    if request.param == "sqlite":
        return None
    return request.getfixturevalue("pg_url")


@pytest.fixture
def start_server(tmp_path: Path, request: pytest.FixtureRequest) -> Iterator[Any]:
    started: list[ServerProcess] = []
    url = request.getfixturevalue("database") if "database" in request.fixturenames else None

    def start(env: dict[str, str] | None = None, data_dir: Path | None = None, database_url: str | None = None) -> ServerProcess:
        srv = ServerProcess(data_dir or (tmp_path / "data"), env, database_url=database_url or url).start()
        started.append(srv)
        return srv

    yield start
    for srv in started:
        srv.stop()


@pytest.fixture(scope="session")
def browser(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    path = requires.chromium()
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        requires.missing("the playwright package (the browser tests' driver)", "pip install -e '.[dev]'")
    with sync_playwright() as p:
        b = p.chromium.launch(
            executable_path=str(niced_chromium(tmp_path_factory.mktemp("chromium"), path)), headless=True, args=CHROMIUM_ARGS
        )

        # Every Playwright wait in a test waits for a page to get somewhere; the bounds a test
        # holds are numbers it asserts. Playwright's 30 s ran out at a load of 32 on two cores.
        def patient(make: Any) -> Any:
            """`make` (a new context, or a page of its own) with the tests' display and waits."""

            def made(**kw: Any) -> Any:
                kw.setdefault("device_scale_factor", DEVICE_SCALE)
                target = make(**kw)
                if not SCREENSHOTS:
                    target.add_init_script(DISPLAY_20HZ)
                target.set_default_timeout(PAGE_WAIT_MS)
                return target

            return made

        b.new_context, b.new_page = patient(b.new_context), patient(b.new_page)
        try:
            yield b
        finally:
            b.close()


@pytest.fixture(autouse=True)
def _close_pages(request: pytest.FixtureRequest) -> Iterator[None]:
    """A page a browser test leaves open keeps drawing (software WebGL) for the rest of the
    worker's session, taking CPU from every later test's server: each test's contexts close
    after it."""
    b = request.getfixturevalue("browser") if "browser" in request.fixturenames else None
    yield
    for ctx in b.contexts if b is not None else ():
        ctx.close()


@pytest.fixture(scope="session")
def one_trial_export(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Read-only: a test that changes an export copies it first."""
    from experiments.simulation.simulate import simulate_experiment

    out = tmp_path_factory.mktemp("one-trial") / "export"
    return simulate_experiment(out, trials_per_condition=[1], conditions=["psi=0.01"], participants=1, seed=3, progress=False, workers=1)
