"""The documentation's examples run and say what they claim."""

from __future__ import annotations

import doctest
import logging
import re
from pathlib import Path

import numpy as np
import pytest

import nashseek as ns

ROOT = Path(__file__).resolve().parents[1]


def _python_blocks(path: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", path.read_text(), flags=re.S)


def test_readme_example_runs_and_converges(capsys):
    blocks = _python_blocks(ROOT / "README.md")
    assert blocks, "README.md should contain a Python example"
    namespace: dict = {}
    exec(compile(blocks[0], "README.md", "exec"), namespace)  # noqa: S102
    res, x_star = namespace["res"], namespace["x_star"]
    # the README promises convergence to about 1e-12 by t1 = 15
    assert res.distance_to(x_star)[-1] < 1e-9
    # x* solves P(x) = 0 for the README's costs, derived by hand here:
    x1, x2, x3 = x_star
    P = [
        2 * (x1 - 1.0) + 0.5 * x2,
        2 * (x2 + 2.0) + 0.5 * (x1 + x3),
        4 * x3 + np.tanh(x3 - x2),
    ]
    np.testing.assert_allclose(P, 0.0, atol=1e-9)
    ax = namespace["ax"]
    assert len(ax.lines) >= 3
    assert "e-" in capsys.readouterr().out


def test_readme_quick_start_has_the_two_commands():
    text = (ROOT / "README.md").read_text()
    quick = text.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    commands = re.findall(r"```bash\n(.*?)\n```", quick, flags=re.S)
    assert commands == [
        "pip install -e . && nashseek reproduce",
        "pip install -e '.[test]' && pytest",
    ]
    ci = (ROOT / ".ci" / "run").read_text()
    assert "pip install -e '.[test]' && pytest" in ci


def test_docstring_examples():
    for module in (ns.domain.game,):
        failures, _ = doctest.testmod(module, verbose=False)
        assert failures == 0


@pytest.mark.slow
def test_readme_solve_example_batches_and_matches_simulate():
    blocks = _python_blocks(ROOT / "README.md")
    namespace: dict = {}
    for block in blocks[:2]:
        exec(compile(block, "README.md", "exec"), namespace)  # noqa: S102
    sols = namespace["sols"]
    assert sols.x.shape == (2, 151, 3)
    assert list(np.asarray(sols.result)) == [ns.Outcome.SUCCESS] * 2
    game, law, graph = namespace["game"], namespace["law"], namespace["graph"]
    one = ns.simulate(game, law, [0.0, 2.0, -1.0], 15.0, graph=graph, n_points=151)
    np.testing.assert_allclose(sols.x[1], one.x, atol=1e-8)


def _nav_files(node) -> list[str]:
    if isinstance(node, str):
        return [node]
    if isinstance(node, list):
        return [f for item in node for f in _nav_files(item)]
    if isinstance(node, dict):
        return [f for value in node.values() for f in _nav_files(value)]
    return []


def test_every_page_of_the_site_exists_and_every_tutorial_is_in_the_nav():
    import yaml

    config = yaml.safe_load((ROOT / "mkdocs.yml").read_text())
    pages = _nav_files(config["nav"])
    for page in pages:
        assert (ROOT / "docs" / page).is_file(), page
    tutorials = {f"tutorials/{p.name}" for p in (ROOT / "docs" / "tutorials").glob("*.py")}
    assert tutorials and tutorials <= set(pages)


def test_relative_links_and_figures_in_the_docs_exist():
    for path in [ROOT / "README.md", *(ROOT / "docs").glob("*.md")]:
        for target in re.findall(r"\]\(([^)#\s]+)\)", path.read_text()):
            if target.startswith(("http://", "https://", "mailto:")):
                continue
            assert (path.parent / target).exists(), f"{path.name} links to missing {target}"


def test_changelog_and_citation_name_the_current_version():
    import yaml

    assert f"## [{ns.__version__}]" in (ROOT / "CHANGELOG.md").read_text()
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    assert cff["version"] == ns.__version__
    assert "2006.09830" in cff["preferred-citation"]["url"]


def test_the_readme_toml_example_is_the_file_it_names():
    import tomllib

    text = (ROOT / "README.md").read_text()
    (block,) = re.findall(r"```toml\n(.*?)```", text, flags=re.S)
    named = re.search(r"# nashseek run (\S+)", block).group(1)
    assert tomllib.loads(block) == tomllib.loads((ROOT / named).read_text())


def test_the_sites_math_needs_no_network_and_it_links_no_missing_repository():
    # issue 18: the docs' math was raw TeX offline (MathJax came from a CDN), and repo_url
    # pointed at a GitHub project that does not exist
    import yaml

    config = yaml.safe_load((ROOT / "mkdocs.yml").read_text())
    assert "repo_url" not in config
    scripts = config["extra_javascript"]
    assert not any(s.startswith(("http://", "https://", "//")) for s in scripts), scripts
    for script in scripts:
        assert (ROOT / "docs" / script).is_file(), script
    assert "mathjax/tex-svg.js" in " ".join(scripts)
    (jupyter,) = [p["mkdocs-jupyter"] for p in config["plugins"] if "mkdocs-jupyter" in p]
    assert not jupyter["custom_mathjax_url"].startswith("http")  # no CDN MathJax 2 either


def test_the_readme_says_at_which_tolerance_1000_firms_take_100_s():
    # issue 18: the claim held at rtol = 1e-4 only
    text = " ".join((ROOT / "README.md").read_text().split())
    claim = text.index("1000 Cournot firms")
    assert "rtol = 1e-4" in text[claim - 200 : claim + 400]
    assert "default tolerances" in text[claim : claim + 600]


def test_every_docstring_parses_without_a_warning(caplog):
    """The API pages render every docstring with griffe's NumPy parser, and ``mkdocs build
    --strict`` fails on its first warning (a paragraph inside ``Parameters`` reads as a
    parameter); the same parse here fails in seconds, before the site is built."""
    import griffe

    package = griffe.load("nashseek", search_paths=[str(ROOT / "src")], docstring_parser="numpy")

    def parse(obj):
        if obj.docstring is not None:
            obj.docstring.parse("numpy")
        for member in obj.members.values():
            if not member.is_alias:
                parse(member)

    with caplog.at_level(logging.WARNING, logger="griffe"):
        parse(package)
    assert not [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING]
