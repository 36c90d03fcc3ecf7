"""A persistent compilation cache for the command line.

Every ``nashseek`` command compiles its programs (a solve of each law, the analysis'
Jacobians) in a new process, and compiling is most of what a short command costs. JAX can
keep compiled programs on disk and load them in a later process
(:func:`enable`): the command line turns that on, in a directory of the user's cache
(``~/.cache/nashseek`` on Linux, or what ``NASHSEEK_CACHE_DIR`` names; ``off`` turns it
off, and so does ``nashseek --no-cache``). Importing nashseek as a library changes
nothing: a program of one's own turns JAX's cache on itself
(``jax.config.update("jax_compilation_cache_dir", ...)``), and the command line leaves a
cache that is already on alone.

A cache is only ever read on the machine and with the libraries that wrote it: each
combination of JAX, jaxlib, equinox, diffrax, Python, the processor (its model and
instruction set) and the XLA flags has its own subdirectory, so an entry from another
version or from another machine sharing the home directory is never loaded (JAX's own keys
already hold the jaxlib version and the compile options, not the processor). A directory
that cannot be written leaves the cache off; an unreadable or damaged entry is compiled
again (JAX's warning about it is not shown).
"""

from __future__ import annotations

import hashlib
import os
import platform
import sys
import tempfile
import warnings
from pathlib import Path

__all__ = ["CACHE_ENV", "OFF", "enable", "fingerprint", "default_directory"]

#: The environment variable that names the cache's directory, or turns it off (:data:`OFF`).
CACHE_ENV = "NASHSEEK_CACHE_DIR"
#: The values of :data:`CACHE_ENV` that turn the cache off.
OFF = ("off", "0", "no", "false", "none")
#: Programs that compile faster than this are not written (they cost more to load).
MIN_COMPILE_S = 0.2


def default_directory() -> Path:
    """The user's cache directory for nashseek (``platformdirs.user_cache_dir``)."""
    import platformdirs

    return Path(platformdirs.user_cache_dir("nashseek", appauthor=False))


def _processor() -> str:
    """The processor's model and instruction-set flags (Linux), else what Python knows."""
    try:
        with open("/proc/cpuinfo") as fh:
            lines = fh.read().splitlines()
    except OSError:
        lines = []
    keys = ("model name", "flags", "features", "cpu model", "isa")
    found = {}
    for line in lines:
        key, _, value = line.partition(":")
        key = key.strip().lower()
        if key in keys and key not in found:
            found[key] = " ".join(sorted(value.split()))
    described = [f"{key}={value}" for key, value in sorted(found.items())]
    return "|".join([platform.machine(), platform.processor(), *described])


def fingerprint() -> str:
    """A short hash of what a compiled program depends on beyond its own code: the
    versions of JAX, jaxlib, equinox, diffrax and Python, the processor and the XLA flags."""
    import diffrax
    import equinox
    import jax
    import jaxlib

    parts = [
        f"jax {jax.__version__}",
        f"jaxlib {jaxlib.__version__}",
        f"equinox {equinox.__version__}",
        f"diffrax {diffrax.__version__}",
        f"python {sys.version}",
        f"system {platform.system()}",
        f"processor {_processor()}",
        f"XLA_FLAGS {os.environ.get('XLA_FLAGS', '')}",
        f"EQX_ON_ERROR {os.environ.get('EQX_ON_ERROR', '')}",
    ]
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:16]


def _writable(directory: Path) -> bool:
    try:
        directory.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=directory, prefix=".probe-"):
            pass
    except OSError:
        return False
    return True


def enable(setting: str | None = None) -> Path | None:
    """Turn JAX's persistent compilation cache on for this process, in nashseek's cache
    directory of this machine (see the module docstring); the directory, or None where it
    stays off: ``setting`` (default: the environment's :data:`CACHE_ENV`) is one of
    :data:`OFF`, JAX's cache is already on, or the directory cannot be written."""
    import jax

    if getattr(jax.config, "jax_compilation_cache_dir", None):  # JAX_COMPILATION_CACHE_DIR
        return None
    setting = os.environ.get(CACHE_ENV) if setting is None else setting
    if setting is not None and setting.strip().lower() in OFF:
        return None
    base = Path(setting).expanduser() if setting else default_directory()
    directory = base / "xla" / fingerprint()
    if not _writable(directory):
        return None
    jax.config.update("jax_compilation_cache_dir", os.fspath(directory))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_S)
    # a damaged entry is compiled again: JAX warns of it, which is noise on the command line
    warnings.filterwarnings("ignore", message="Error (reading|writing) persistent compilation")
    return directory
