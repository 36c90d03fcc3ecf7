"""The package's layers: no module imports one above it, so there are no cycles."""

from __future__ import annotations

import pkgutil
import tomllib
from pathlib import Path

import networkx as nx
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
    for data in ("nashseek.edge", "nashseek.domain", "nashseek.analysis", "nashseek.models"):
        assert flat.index(data) > flat.index("nashseek.plotting")


def test_import_contract_holds():
    cli = pytest.importorskip("importlinter.cli")
    code = cli.lint_imports(config_filename=str(ROOT / "pyproject.toml"), no_cache=True)
    assert code == 0, "run `lint-imports` to see which import goes upwards"


def test_no_module_imports_form_a_cycle():
    # the layers contract orders the top-level modules; this also covers the modules
    # inside a subpackage (experiments, analysis, laws), imports in functions included
    grimp = pytest.importorskip("grimp")
    graph = grimp.build_graph("nashseek")
    imports = nx.DiGraph()
    for module in graph.modules:
        for imported in graph.find_modules_directly_imported_by(module):
            if imported.startswith("nashseek") and imported != module:
                # a package importing its own submodules (its __init__) is not a cycle
                if not imported.startswith(module + "."):
                    imports.add_edge(module, imported)
    cycles = [c for c in nx.simple_cycles(imports) if len(c) > 1]
    assert cycles == [], f"import cycles: {cycles[:3]}"
