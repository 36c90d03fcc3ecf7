"""The package's layers: no module imports one above it, so there are no cycles."""

from __future__ import annotations

import pkgutil
import tomllib
from pathlib import Path

import pytest

import nashseek

ROOT = Path(__file__).resolve().parents[1]


def layers() -> list[set[str]]:
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    (contract,) = config["contracts"]
    return [{m.strip() for m in layer.split("|")} for layer in contract["layers"]]


def test_every_module_has_a_layer():
    named = set().union(*layers())
    modules = {f"nashseek.{m.name}" for m in pkgutil.iter_modules(nashseek.__path__)}
    assert modules - named == set(), "add new modules to [tool.importlinter] in pyproject.toml"
    assert named - modules == set()


def test_data_classes_sit_below_the_view_layer():
    order = [sorted(layer) for layer in layers()]
    flat = [m for layer in order for m in layer]
    for data in ("nashseek._result", "nashseek._graph", "nashseek.analysis", "nashseek._game"):
        assert flat.index(data) > flat.index("nashseek.plotting")


def test_import_contract_holds():
    cli = pytest.importorskip("importlinter.cli")
    code = cli.lint_imports(config_filename=str(ROOT / "pyproject.toml"), no_cache=True)
    assert code == 0, "run `lint-imports` to see which import goes upwards"
