"""The first example of each page of the site runs as it is written, and its runs converge:
no error, no warning (a growing distance, a failed solve, gains that are unstable or slow),
every run ``ok``."""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import pytest

import nashseek as ns
from nashseek.errors import NashseekWarning

DOCS = Path(__file__).resolve().parents[1] / "docs"
#: What every page takes as imported.
PRELUDE = "from typing import Any\nimport numpy as np\nimport nashseek as ns\n"
#: Pages whose first block is not run here, and why.
NOT_RUN = {
    "development.md": "a pattern for a test of the suite (pytest decorators)",
    "experiments.md": "an include of examples/custom_law.py, which tests/test_config.py runs",
    "model_free.md": "300 s of a value game, 2.5 minutes of host callbacks; its numbers come "
    "from benchmarks/model_free.py, and tests/test_extremum.py runs value games",
}


def first_example(page: Path) -> str | None:
    found = re.search(r"```python\n(.*?)```", page.read_text(), re.S)
    return None if found is None else found.group(1)


PAGES = sorted(p.name for p in DOCS.glob("*.md") if first_example(p) is not None)


def test_every_page_with_python_is_run_or_says_why_not():
    assert set(NOT_RUN) <= set(PAGES)
    assert {"analysis.md", "communication.md", "constraints.md", "plants.md"} <= set(PAGES)


#: Pages whose first example compiles for long (seconds): run in the full tier.
SLOW = {"robots.md": 7}


@pytest.mark.parametrize(
    "name",
    [
        pytest.param(n, marks=pytest.mark.slow) if n in SLOW else n
        for n in PAGES
        if n not in NOT_RUN
    ],
)
def test_the_first_example_of_each_page_runs_and_converges(name):
    code = first_example(DOCS / name)
    namespace: dict = {}
    with warnings.catch_warnings():
        warnings.simplefilter("error", NashseekWarning)
        exec(compile(PRELUDE + code, f"docs/{name}", "exec"), namespace)  # noqa: S102
    runs = [v for v in namespace.values() if isinstance(v, ns.SimulationResult)]
    for run in runs:
        assert run.ok.all() if hasattr(run.ok, "all") else run.ok
        assert "growing" not in run.stats
