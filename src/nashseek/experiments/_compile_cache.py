"""Compiled programs kept between runs of the command line (JAX's persistent cache).

The first ``nashseek reproduce`` on a machine compiles the four laws' solves (about two
seconds each here); later runs read them from ``~/.cache/nashseek/jax`` (``$XDG_CACHE_HOME``
is honoured) instead. Only the command line turns the cache on: the library never changes
``jax.config``. ``NASHSEEK_NO_CACHE=1`` turns it off; a cache directory of the user's own
(``JAX_COMPILATION_CACHE_DIR``) is left as it is.
"""

from __future__ import annotations

import os
from pathlib import Path

import jax

__all__ = ["enable", "cache_dir"]

#: Programs that took less than this to compile are not worth a file (seconds).
MIN_COMPILE_S = 0.5


def cache_dir() -> Path:
    """Where the command line keeps compiled programs."""
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "nashseek" / "jax"


def enable() -> Path | None:
    """Turn the persistent compilation cache on (unless asked not to); its directory."""
    if os.environ.get("NASHSEEK_NO_CACHE", "").strip() not in ("", "0"):
        return None
    own = getattr(jax.config, "jax_compilation_cache_dir", None)
    if own:  # the user's own
        return Path(own)
    path = cache_dir()
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:  # a read-only home: compile every time, as without a cache
        return None
    jax.config.update("jax_compilation_cache_dir", os.fspath(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_S)
    return path
