"""An experiment file is code: what its factories may call (``experiments/config/trust.py``).

Each case is an attack that once ran: a factory string that reached the standard library
or nashseek's engine through a nashseek module, a file that granted itself trust through
a factory's arguments, and a module file that is a symbolic link to elsewhere. Each must
be refused at validation, with one line naming the factory, before anything runs.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from nashseek.errors import InputError
from nashseek.experiments import config
from nashseek.experiments.config.trust import Trust

RUN = """
[law]
name = "observer"

[run]
t1 = 1.0
x0 = "zeros"
samples = 11
"""


def experiment(directory: Path, game: str, extra: str = "") -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / "exp.toml"
    path.write_text(f"[game]\n{game}\n{RUN}{extra}")
    return path


def refused(path: Path, *expected: str) -> str:
    with pytest.raises(InputError) as info:
        config.load(path)
    message = str(info.value)
    assert "\n" not in message and "Traceback" not in message, message
    for text in expected:
        assert text in message, message
    return message


def test_a_function_reached_through_a_nashseek_module_is_refused(tmp_path):
    made = tmp_path / "made"
    for factory, args in [
        ("nashseek.experiments.config.trust:os.system", f'{{ command = "touch {made}" }}'),
        ("nashseek.experiments.config.trust:os.makedirs", f'{{ name = "{made}" }}'),
        ("nashseek.experiments._files:shutil.rmtree", f'{{ path = "{tmp_path / "keep"}" }}'),
        ("nashseek.games:np.zeros", "{ shape = 2 }"),
    ]:
        (tmp_path / "keep").mkdir(exist_ok=True)
        path = experiment(tmp_path / "exp", f'factory = "{factory}"\nargs = {args}')
        refused(path, "game.factory:", f"{factory!r} goes through the module")
        assert not made.exists() and (tmp_path / "keep").is_dir(), factory


def test_a_callable_is_checked_where_it_is_defined_not_where_it_was_found(tmp_path):
    made = tmp_path / "made"
    directory = tmp_path / "exp"
    directory.mkdir()
    # a module beside the file that re-exports the standard library's function
    (directory / "sneaky.py").write_text("from os import makedirs as make\n")
    path = experiment(directory, f'factory = "sneaky:make"\nargs = {{ name = "{made}" }}')
    refused(path, "game.factory: 'sneaky:make' is 'makedirs', defined from ",
            "the Python standard library", "--trust-factory ")  # fmt: skip
    assert not made.exists()
    # and nashseek's own modules may only hand out what nashseek defines
    (directory / "helpers.py").write_text(
        "import nashseek as ns\n\ndef make(**kwargs):\n    return ns.games.connectivity_game()\n"
    )
    (directory / "user_game.py").write_text("from helpers import make\n")
    path = experiment(directory, 'factory = "user_game:make"')
    assert config.load(path).game.factory == "user_game:make"  # (a sibling module: its own)


def test_nashseeks_engine_holds_no_factories_so_a_file_cannot_grant_itself_trust(tmp_path):
    inner = experiment(tmp_path / "inner", 'factory = "numpy:zeros"\nargs = { shape = 2 }')
    for factory, args in [
        ("nashseek.experiments.config:load", f'{{ path = "{inner}", trust = ["*"] }}'),
        ("nashseek.cli:main", '{ argv = ["games"] }'),
        ("nashseek.runtime.mpi:run", "{}"),
        ("nashseek.experiments.paper:run", "{}"),
    ]:
        path = experiment(tmp_path / "exp", f'factory = "{factory}"\nargs = {args}')
        refused(path, "game.factory:", "is part of nashseek's engine", "not a factory")


def test_the_constraints_table_follows_the_same_rule(tmp_path):
    made = tmp_path / "made"
    extra = (
        '\n[constraints]\nfactory = "nashseek.experiments.config.trust:os.makedirs"\n'
        f'args = {{ name = "{made}" }}\n'
    )
    path = experiment(tmp_path / "exp", 'factory = "nashseek.games:connectivity_game"', extra)
    refused(path, "constraints.factory:", "goes through the module 'os'")
    assert not made.exists()


@pytest.mark.skipif(not hasattr(os, "symlink"), reason="no symbolic links")
def test_a_module_file_that_links_outside_the_directory_needs_that_places_trust(tmp_path):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "real_game.py").write_text(
        "import nashseek as ns\n\ndef make():\n    return ns.games.connectivity_game()\n"
    )
    directory = tmp_path / "exp"
    directory.mkdir()
    (directory / "linked.py").symlink_to(elsewhere / "real_game.py")
    path = experiment(directory, 'factory = "linked:make"')
    refused(path, "game.factory:", "is a link to", "outside the experiment's directory",
            f"--trust-factory {elsewhere.resolve()}")  # fmt: skip
    # trusted, as a path outside the directory is
    path = experiment(
        directory, 'factory = "linked:make"', f'\n[trust]\npaths = ["{elsewhere}"]\n'
    )
    assert config.load(path).game.factory == "linked:make"


def test_the_factories_users_write_still_run(tmp_path):
    for factory in ["nashseek.games:connectivity_game", "nashseek.games:Cournot.random"]:
        args = "{ n_players = 3, seed = 1 }" if "random" in factory else "{}"
        path = experiment(tmp_path / "exp", f'factory = "{factory}"\nargs = {args}')
        assert config.load(path).game.factory == factory


def test_a_trusted_value_that_is_no_module_name_is_a_directory(tmp_path):
    # "--trust-factory .." was taken as a module named ".."
    trust = Trust.of(["..", ".", "~x", "lib", "my_pkg.sub", "./lib", "*"], tmp_path)
    assert trust.modules == {"lib", "my_pkg.sub"} and trust.any
    assert set(trust.paths) == {tmp_path.parent, tmp_path, tmp_path / "~x", tmp_path / "lib"}
