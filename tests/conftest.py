"""Shared fixtures. The reference mathematics is in ``_reference.py`` and the
cached games, graphs and simulations in ``_cases.py``."""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile

import _nashseek_launcher

#: One persistent XLA compilation cache for the whole run, shared by the test workers and
#: by the processes the tests start (the CLI, ``mpiexec``, Dask workers inherit the
#: environment): the suite compiles the same programs (the paper's game under each law,
#: at the same shapes) in many files, and each compile then happens once. A fresh
#: directory per run, so a run's time does not depend on an earlier one; the process that
#: made it removes it. Programs with a host callback are never cached, and diffrax checks
#: ``saveat.ts`` with one (``equinox.error_if``) unless ``EQX_ON_ERROR=nan``; nashseek
#: checks the times itself before it calls diffrax (``simulate``, ``simulate_batch``), so
#: the check is not what the suite tests. Both must be set before equinox is imported.
if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    _CACHE = tempfile.mkdtemp(prefix="nashseek-tests-xla-")
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _CACHE
    atexit.register(shutil.rmtree, _CACHE, ignore_errors=True)
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.1")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")
os.environ.setdefault("EQX_ON_ERROR", "nan")
#: XLA's quick compile (``_nashseek_launcher.QUICK_COMPILE_FLAGS``): the suite's programs run
#: for milliseconds and take seconds to compile, and about a quarter of that goes.
_nashseek_launcher.quick_compile()

import matplotlib  # noqa: E402

matplotlib.use("Agg")

import gc  # noqa: E402

import jax  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from hypothesis import HealthCheck, settings  # noqa: E402

import _cases  # noqa: E402
import _reference as ref  # noqa: E402
import nashseek as ns  # noqa: E402, F401  (enables float64 before any test runs)


def pytest_addoption(parser):
    parser.addoption(
        "--compile-report",
        action="store_true",
        default=False,
        help="print, per test file, the JAX programs compiled and the seconds spent tracing "
        "and compiling them (tests/_compile_report.py)",
    )


def pytest_configure(config):
    if config.getoption("--compile-report"):
        import _compile_report

        _compile_report.install()
        config.pluginmanager.register(_compile_report, "compile-report")


#: The files that take longest (seconds of test time with coverage, from the full tier's
#: ``--durations=0`` on 2 cores, 2026-12-22): the
#: workers take whole files (``--dist loadfile``), in collection order, so these go first and
#: the short ones fill in at the end, rather than one long file starting last and running
#: alone. A file not listed runs after them; refresh the list when a file grows past 30 s.
LONGEST_FIRST = {
    "test_robots.py": 134,
    "test_mpi.py": 122,
    "test_noise.py": 100,
    "test_studies.py": 79,
    "test_held.py": 67,
    "test_solve.py": 67,
    "test_imex.py": 66,
    "test_fuzz.py": 59,
    "test_edge.py": 54,
    "test_batch.py": 51,
    "test_hostile.py": 51,
    "test_communication.py": 49,
    "test_study_robots.py": 46,
    "test_reproduce_paths.py": 39,
    "test_bench.py": 38,
    "test_cli_analyze.py": 37,
    "test_user_law.py": 37,
    "test_hostile_cli.py": 36,
    "test_cluster.py": 34,
    "test_convergence.py": 34,
    "test_growth.py": 33,
    "test_estimators.py": 32,
    "test_extremum.py": 31,
    "test_config.py": 31,
    "test_plants.py": 26,
}


@pytest.hookimpl(tryfirst=True)  # before ``-m`` deselects by the marks added here
def pytest_collection_modifyitems(config, items):
    _mark_fast_cases(items)
    _mark_covered_elsewhere(items)
    items.sort(key=lambda item: -LONGEST_FIRST.get(item.path.name, 0))  # (stable)


def _mark_fast_cases(items) -> None:
    """``@pytest.mark.fast_cases(n)`` on a parametrized test: its first ``n`` cases (in
    collection order) run in the fast tier, and every other case is marked ``slow`` (it
    runs in the full tier). For tests whose cases each compile their own programs and
    check the same code on other games, laws or gains."""
    seen: dict[tuple[str, str], int] = {}
    for item in items:
        mark = item.get_closest_marker("fast_cases")
        if mark is None:
            continue
        key = (str(item.path), item.originalname)
        seen[key] = seen.get(key, 0) + 1
        if seen[key] > (mark.args[0] if mark.args else 1):
            item.add_marker(pytest.mark.slow)


#: The tests whose every line other tests also run, measured (``tests/_covered_elsewhere.py``
#: writes the list from a run with per-test coverage contexts): they carry
#: ``covered_elsewhere`` as if marked by hand.
COVERED_ELSEWHERE = os.path.join(os.path.dirname(__file__), "covered_elsewhere.txt")


def _listed_covered_elsewhere() -> frozenset[str]:
    with open(COVERED_ELSEWHERE) as fh:
        return frozenset(line.strip() for line in fh if line.strip() and line[0] != "#")


def _mark_covered_elsewhere(items) -> None:
    listed = _listed_covered_elsewhere()
    for item in items:
        if item.nodeid in listed:
            item.add_marker(pytest.mark.covered_elsewhere)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_call(item):
    """``@pytest.mark.covered_elsewhere``: the test's call runs with coverage's tracer off
    (its setup is still measured). For tests whose every line other tests also run
    (docs/development.md): the tracer slows JAX's tracing by a third to a half.
    ``covered_elsewhere(processes=True)``: the processes the test starts (the command line,
    ``mpiexec``) run without it too. (pytest-cov's own ``no_cover`` marker fails under
    ``--no-cov``, the fast tier.) A run with per-test contexts (``--cov-context=test``,
    which measures the list itself) traces every test."""
    mark = item.get_closest_marker("covered_elsewhere")
    cov = None
    if mark is not None and item.config.getoption("cov_context", None) is None:
        import coverage

        cov = coverage.Coverage.current()
    if cov is None:
        yield
        return
    children = os.environ.pop(_CHILD_COVERAGE, None) if mark.kwargs.get("processes") else None
    cov.stop()
    try:
        yield
    finally:
        cov.start()
        if children is not None:
            os.environ[_CHILD_COVERAGE] = children


#: What coverage's ``patch = ["subprocess"]`` sets for the processes a test starts.
_CHILD_COVERAGE = "COVERAGE_PROCESS_CONFIG"


settings.register_profile(
    "nashseek",
    max_examples=15,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
    derandomize=True,  # reproducible runs; the suite must not flake
    database=None,
)
settings.register_profile(
    "hunt",  # a longer random search, for the fuzz suite: --hypothesis-profile=hunt
    max_examples=200,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
    derandomize=False,
    database=None,
)
settings.load_profile("nashseek")

#: Each program XLA compiles for the CPU maps a few hundred memory regions (about 230 for a
#: simulation), and the process keeps them while JAX caches the program. A test worker that
#: compiles thousands of programs reaches the kernel's limit (vm.max_map_count, 65530 by
#: default), and the next compile then dies of a segmentation fault inside XLA (seen in full
#: runs on 2 workers, where each worker runs half the suite in one process).
MAX_MAPS = 20_000
_MAPS = "/proc/self/maps"


def _memory_maps() -> int:
    with open(_MAPS, "rb") as fh:
        return sum(1 for _ in fh)


@pytest.fixture(autouse=True)
def _bounded_memory_maps():
    """After a test, empty JAX's caches if this process holds many memory maps."""
    yield
    if os.path.exists(_MAPS) and _memory_maps() > MAX_MAPS:
        jax.clear_caches()
        gc.collect()


@pytest.fixture(scope="session")
def paper_game():
    return _cases.game("paper")


@pytest.fixture(scope="session")
def paper_x_star():
    return ref.paper_ne()


@pytest.fixture(scope="session")
def ring5():
    return _cases.graph("ring", 5)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


# random games and graphs shared by the analysis tests


@pytest.fixture(scope="module")
def g3():
    return ns.games.random_quadratic_game([1, 1, 1], seed=1)


@pytest.fixture(scope="module")
def g4():
    return ns.games.random_quadratic_game([1, 1, 1, 1], seed=3)


@pytest.fixture(scope="module")
def graph4():
    return ns.Graph.random_connected(4, 0.5, seed=1)
