"""The ``nashseek`` console script's entry point, outside the package on purpose.

What must be decided before equinox and JAX are first imported is decided here, and only
for the command line: importing :mod:`nashseek` as a library changes nothing.

* Equinox reads ``EQX_ON_ERROR`` once, at import. With its default, diffrax checks a
  solve's saved times with a host callback, and JAX never writes a program with a host
  callback to its persistent compilation cache, so no solve would be kept between two
  commands. The command line checks the saved times itself before it solves
  (``simulate``, ``simulate_batch``), so it runs with ``EQX_ON_ERROR=nan`` (unless the
  environment says otherwise) and keeps its compiled solves
  (:mod:`nashseek.experiments._cache`).
* ``nashseek reproduce`` spends most of its time compiling four programs that then run for
  milliseconds, so it asks XLA for a quick compile (:data:`QUICK_COMPILE_FLAGS`, see
  :func:`quick_compile`): half the compile time, the same numbers to about 1e-10.
  The test suite compiles the same way (``tests/conftest.py``); ``bench``, which measures
  run times, and every other command compile with XLA's defaults. It also draws its 14
  figures in two worker processes, forked here while the process has one thread
  (:mod:`_nashseek_figures`).
"""

from __future__ import annotations

import os
import sys
from collections.abc import MutableMapping
from importlib import metadata

#: XLA settings for the CPU that trade a program's speed for its compile time: no LLVM
#: optimisation, and XLA's classic fusion emitters instead of the newer ones. Measured on the
#: paper's four laws (jaxlib 0.10, 2 cores, 2026-12-22): 5.1 s of compiling down to 2.3 s
#: (3.8 s with the first flag alone), the distributed laws' runs about 1.4x slower (0.07 s to
#: 0.10 s at t1 = 10), trajectories equal to 4e-11; the fast test tier took 2:39, not 3:30.
#: A program compiled so rounds in the last bit otherwise than one compiled with XLA's
#: defaults, and two programs of one computation (a sum written two ways) can differ by
#: their rounding: the suite's checks allow that.
QUICK_COMPILE_FLAGS = ("--xla_backend_optimization_level=0", "--xla_cpu_use_fusion_emitters=false")

#: The jaxlib releases (major, minor) on which these flags were checked. XLA aborts the
#: process on a flag it does not know, so other releases compile with XLA's defaults.
CHECKED_JAXLIB = ((0, 10),)


def _jaxlib_release() -> tuple[int, int] | None:
    try:
        major, minor = metadata.version("jaxlib").split(".")[:2]
        return int(major), int(minor)
    except (metadata.PackageNotFoundError, ValueError):
        return None


def quick_compile(environ: MutableMapping[str, str] | None = None) -> bool:
    """Add :data:`QUICK_COMPILE_FLAGS` to ``XLA_FLAGS`` in ``environ`` (default
    ``os.environ``), before JAX starts its CPU backend; True when they were added. Nothing
    changes where the installed jaxlib is not one of :data:`CHECKED_JAXLIB`, or where
    ``XLA_FLAGS`` already sets any of them (the user's choice wins)."""
    environ = os.environ if environ is None else environ
    if _jaxlib_release() not in CHECKED_JAXLIB:
        return False
    current = environ.get("XLA_FLAGS", "")
    if any(flag.split("=")[0] in current for flag in QUICK_COMPILE_FLAGS):
        return False
    environ["XLA_FLAGS"] = " ".join([current, *QUICK_COMPILE_FLAGS]).strip()
    return True


def _command(argv: list[str]) -> str | None:
    """The subcommand's name: the first argument that is not an option."""
    return next((arg for arg in argv if not arg.startswith("-")), None)


def main() -> int:
    os.environ.setdefault("EQX_ON_ERROR", "nan")
    if _command(sys.argv[1:]) == "reproduce":
        quick_compile()
        import _nashseek_figures

        _nashseek_figures.start_pool()  # (before JAX starts its threads: see the module)
    from nashseek.cli import main as command_line  # (imports equinox and JAX, now)

    return command_line()
