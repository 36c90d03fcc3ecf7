"""The command line's persistent compilation cache (``nashseek.experiments._cache``).

In this process JAX's cache is the suite's own (conftest.py), so the fast tests switch
JAX's setting off and back around each call of ``enable``; the slow one runs the console
script in fresh processes, as a user does.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import jax
import pytest

import _nashseek_launcher
from nashseek.experiments import _cache


@pytest.fixture
def no_jax_cache():
    """JAX's cache setting off for the test (as in a fresh process), restored after."""
    keep = {
        name: getattr(jax.config, name)
        for name in ("jax_compilation_cache_dir", "jax_persistent_cache_min_compile_time_secs")
    }
    jax.config.update("jax_compilation_cache_dir", None)
    yield
    for name, value in keep.items():
        jax.config.update(name, value)


def test_the_cache_goes_in_a_directory_of_this_machine_and_these_libraries(tmp_path, no_jax_cache):
    used = _cache.enable(os.fspath(tmp_path))
    assert used == tmp_path / "xla" / _cache.fingerprint()
    assert used.is_dir() and list(used.iterdir()) == []  # (the write probe is removed)
    assert jax.config.jax_compilation_cache_dir == os.fspath(used)
    assert jax.config.jax_persistent_cache_min_compile_time_secs == _cache.MIN_COMPILE_S
    assert len(_cache.fingerprint()) == 16 and _cache.fingerprint() == _cache.fingerprint()


def test_another_processor_or_library_gets_another_directory(monkeypatch):
    here = _cache.fingerprint()
    monkeypatch.setattr(_cache, "_processor", lambda: "x86_64|flags=sse2")
    elsewhere = _cache.fingerprint()
    monkeypatch.setattr(jax, "__version__", "0.0.1")
    older = _cache.fingerprint()
    assert len({here, elsewhere, older}) == 3
    monkeypatch.undo()
    monkeypatch.setenv("XLA_FLAGS", "--xla_backend_optimization_level=1")  # (not the suite's)
    assert _cache.fingerprint() != here


@pytest.mark.parametrize("setting", ["off", "OFF", "0", "no", "false", "none"])
def test_off_leaves_the_cache_off(setting, no_jax_cache):
    assert _cache.enable(setting) is None
    assert not jax.config.jax_compilation_cache_dir


def test_the_environment_names_the_directory_or_turns_it_off(tmp_path, monkeypatch, no_jax_cache):
    monkeypatch.setenv(_cache.CACHE_ENV, "off")
    assert _cache.enable() is None
    monkeypatch.setenv(_cache.CACHE_ENV, os.fspath(tmp_path / "mine"))
    assert _cache.enable() == tmp_path / "mine" / "xla" / _cache.fingerprint()


def test_an_unwritable_directory_leaves_the_cache_off(tmp_path, no_jax_cache):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")  # (a directory cannot be made below a file)
    assert _cache.enable(os.fspath(blocker)) is None
    assert not jax.config.jax_compilation_cache_dir
    if os.geteuid() != 0:  # (root writes anywhere)
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        assert _cache.enable(os.fspath(locked)) is None


def test_a_cache_already_on_is_left_alone(tmp_path):
    before = jax.config.jax_compilation_cache_dir
    assert before  # (the suite's own)
    assert _cache.enable(os.fspath(tmp_path)) is None
    assert jax.config.jax_compilation_cache_dir == before
    assert not (tmp_path / "xla").exists()


EXPERIMENT = """
[game]
factory = "nashseek.games:Cournot"
args = { a = 20.0, b = 2.0, c = [1.0, 1.5, 2.0], d = [0.4, 0.5, 0.3] }
[law]
name = "observer"
[run]
t1 = 2.0
x0 = "zeros"
samples = 5
"""


def _nashseek(tmp_path: Path, cache: Path, out: str) -> tuple[subprocess.CompletedProcess, dict]:
    """``nashseek run`` in a fresh process (the console script's entry), with ``cache`` as
    its cache directory and none of the suite's JAX settings."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("JAX_", "EQX_"))}
    env[_cache.CACHE_ENV] = os.fspath(cache)
    code = "import sys; from _nashseek_launcher import main; sys.exit(main())"
    proc = subprocess.run(
        [sys.executable, "-c", code, "run", "exp.toml", "--out", out, "--dpi", "10"],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc, json.loads((tmp_path / out / "summary.json").read_text())


@pytest.mark.slow  # three fresh processes, each importing JAX
@pytest.mark.covered_elsewhere(processes=True)
def test_a_damaged_or_foreign_cache_is_compiled_again_without_a_word(tmp_path):
    (tmp_path / "exp.toml").write_text(EXPERIMENT)
    cache = tmp_path / "cache"
    # entries of another version (another fingerprint): never read
    foreign = cache / "xla" / "0123456789abcdef"
    foreign.mkdir(parents=True)
    (foreign / "jit__solve-00-cache").write_bytes(b"not an executable")
    first, reference = _nashseek(tmp_path, cache, "a")
    mine = [p for p in (cache / "xla").iterdir() if p != foreign]
    # (the console script's environment is this process's: EQX_ON_ERROR=nan, the same XLA_FLAGS)
    assert len(mine) == 1 and mine[0].name == _cache.fingerprint()
    entries = sorted(mine[0].glob("*-cache"))
    assert any(p.name.startswith("jit__solve") for p in entries)  # the solve was kept
    # a warm run reads them; a damaged entry is compiled again, with no warning printed
    warm, again = _nashseek(tmp_path, cache, "b")
    assert again["runs"][0]["final_x"] == reference["runs"][0]["final_x"]
    for entry in entries:
        entry.write_bytes(entry.read_bytes()[:20])
    damaged, third = _nashseek(tmp_path, cache, "c")
    assert third["runs"][0]["final_x"] == reference["runs"][0]["final_x"]
    assert damaged.stderr == "" and warm.stderr == "" and first.stderr == ""
    shutil.rmtree(cache)


def test_the_quick_compile_flags_are_added_once_and_never_over_the_users(monkeypatch):
    monkeypatch.setattr(_nashseek_launcher, "_jaxlib_release", lambda: (0, 10))
    env = {}
    assert _nashseek_launcher.quick_compile(env) is True
    assert env["XLA_FLAGS"].split() == list(_nashseek_launcher.QUICK_COMPILE_FLAGS)
    assert _nashseek_launcher.quick_compile(env) is False  # (already there: not twice)
    own = {"XLA_FLAGS": "--xla_backend_optimization_level=3"}
    assert _nashseek_launcher.quick_compile(own) is False
    assert own == {"XLA_FLAGS": "--xla_backend_optimization_level=3"}
    other = {"XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    assert _nashseek_launcher.quick_compile(other) is True
    assert other["XLA_FLAGS"].startswith("--xla_force_host_platform_device_count=2 ")


def test_an_unchecked_jaxlib_compiles_with_xlas_defaults(monkeypatch):
    # XLA aborts the process on a flag it does not know: only checked releases get them
    for release in [(0, 4), (1, 0), None]:
        monkeypatch.setattr(_nashseek_launcher, "_jaxlib_release", lambda r=release: r)
        env = {}
        assert _nashseek_launcher.quick_compile(env) is False and env == {}


def test_only_reproduce_asks_for_a_quick_compile(monkeypatch):
    calls = []
    monkeypatch.setattr(_nashseek_launcher, "quick_compile", lambda: calls.append(1))
    monkeypatch.setattr("nashseek.cli.main", lambda: 0)
    for argv, expected in [
        (["nashseek", "reproduce", "--out", "x"], 1),
        (["nashseek", "--no-cache", "reproduce"], 1),
        (["nashseek", "bench", "--quick"], 0),
        (["nashseek", "run", "reproduce.toml"], 0),
        (["nashseek"], 0),
    ]:
        calls.clear()
        monkeypatch.setattr(sys, "argv", argv)
        assert _nashseek_launcher.main() == 0
        assert len(calls) == expected, argv
