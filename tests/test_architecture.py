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


SRC = ROOT / "src" / "nashseek"
#: the limits of docs/architecture.md: no module over 600 lines, no function over 80
MAX_MODULE_LINES, MAX_FUNCTION_LINES = 600, 80


def _modules() -> list[Path]:
    return sorted(p for p in SRC.rglob("*.py") if "__pycache__" not in p.parts)


def test_no_module_or_function_is_too_long():
    import ast

    long = []
    for path in _modules():
        text = path.read_text()
        rel = path.relative_to(SRC.parent)
        if text.count("\n") > MAX_MODULE_LINES:
            long.append(f"{rel}: {text.count(chr(10))} lines")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                first = node.body[0]
                doc = (
                    first.end_lineno - first.lineno + 1
                    if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant)
                    and isinstance(first.value.value, str)
                    else 0
                )  # fmt: skip
                size = node.end_lineno - node.lineno + 1 - doc
                if size > MAX_FUNCTION_LINES:
                    long.append(f"{rel}:{node.lineno} {node.name}: {size} lines")
    assert long == [], "split these: " + "; ".join(long)


def test_architecture_names_every_module():
    text = (ROOT / "docs" / "architecture.md").read_text()
    missing = []
    for path in _modules():
        rel = path.relative_to(SRC)
        named = f"`{rel.as_posix()}`" in text or f"`nashseek/{rel.as_posix()}`" in text
        if rel.name == "__init__.py" and len(rel.parts) > 1:  # a package: its folder
            named = named or f"`{rel.parent.as_posix()}/`" in text
        if not named:
            missing.append(rel.as_posix())
    assert missing == [], f"docs/architecture.md does not name {missing}"


def test_one_integration_loop():
    # diffeqsolve is called in one module: every path (batch, sampled, noise) goes through solve
    callers = [p.relative_to(SRC).as_posix() for p in _modules()
               if "diffeqsolve(" in p.read_text()]  # fmt: skip
    assert callers == ["core/solve.py"]
