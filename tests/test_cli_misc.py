"""Small commands: ``nashseek --version`` and ``nashseek games``."""

from __future__ import annotations

import pytest

import nashseek as ns
from nashseek import cli


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"nashseek {ns.__version__}"


def test_the_summary_of_study_names_every_study(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["--help"])
    assert exc.value.code == 0
    summary = " ".join(capsys.readouterr().out.split())  # (argparse wraps the lines)
    from nashseek.experiments import studies

    for name in studies.STUDIES:  # communication and model-free were missing
        assert name in summary, name


def test_games_lists_every_builtin_game_with_its_arguments(capsys):
    assert cli.main(["games"]) == 0
    out = capsys.readouterr().out
    for name in ns.games.BUILTIN:
        assert f"  {name}(" in out
    assert "Cournot(a, b, c, d)" in out and "Cournot.random(n_players, *, seed" in out
    for name, factory in ns.games.BUILTIN.items():
        assert name.split(".")[0] in ns.games.__all__
        found = ns.games
        for part in name.split("."):  # what factory = "nashseek.games:NAME" resolves to
            found = getattr(found, part)
        assert found == factory and callable(factory)


def test_python_dash_m_runs_the_command_line():
    import subprocess
    import sys

    out = subprocess.run(
        [sys.executable, "-m", "nashseek", "--version"], capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == f"nashseek {ns.__version__}"
