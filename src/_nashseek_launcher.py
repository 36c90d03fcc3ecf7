"""The ``nashseek`` console script's entry point, outside the package on purpose.

What must be decided before equinox is first imported is decided here, and only for the
command line: importing :mod:`nashseek` as a library changes nothing. Equinox reads
``EQX_ON_ERROR`` once, at import. With its default, diffrax checks a solve's saved times
with a host callback, and JAX never writes a program with a host callback to its
persistent compilation cache, so no solve would be kept between two commands. The command
line checks the saved times itself before it solves (``simulate``, ``simulate_batch``), so
it runs with ``EQX_ON_ERROR=nan`` (unless the environment says otherwise) and keeps its
compiled solves (:mod:`nashseek.experiments._cache`).
"""

from __future__ import annotations

import os


def main() -> int:
    os.environ.setdefault("EQX_ON_ERROR", "nan")
    from nashseek.cli import main as command_line  # (imports equinox, now)

    return command_line()
