"""The factories of an experiment file are code: which of them may run, and how they load.

``[game] factory`` and ``[law] factory`` name a ``"module:callable"`` that is imported
and called while the file is validated, so an experiment file runs code. By default it
may run only two kinds:

- nashseek's own (a module under ``nashseek``, e.g. ``nashseek.games:Cournot``);
- a module under the experiment file's own directory (``factory = "my_game:make"`` with
  ``my_game.py`` beside the file, or in the directory ``path`` names below it).

What is checked is what is called, not only where it was found: the callable's own module
(the one that defines it) must be allowed too, so ``nashseek.games:np.zeros`` or a user
module's ``from os import system`` is refused like ``os:system``; an attribute path may not
pass through a module; nashseek's engine (:data:`ENGINE`: the modules that read, run and
write experiments) holds no factories, so a file cannot call ``nashseek.cli:main`` or
``nashseek.experiments.config:load`` to grant itself trust; and a module file found under
the experiment's directory counts as being where it really is (a symbolic link to a file
elsewhere needs that place's trust).

Anything else is refused with one line that names the way to trust it: an installed
module (the standard library's ``os``, ``shutil``, ``subprocess``, or another package)
and a ``path`` outside the file's directory (``..``, an absolute path). The opt-in is
the caller's (``nashseek run --trust-factory NAME``, ``config.load(..., trust=[NAME])``)
or the file's own ``[trust]`` table, which its author must write (:class:`Trust`).

A module under a directory is loaded from its file (:func:`importlib.util.spec_from_file_location`)
under a name unique to that file, so a module of the same name in another directory is
never used in its place (by a notebook or a Dask worker that loaded one earlier); it is
loaded again when its file changes. While the module is imported and the factory called,
its directory is at the front of ``sys.path`` (for the modules it imports itself) and the
working directory is restored afterwards. A factory that raises, or calls
``sys.exit``, is one line naming it.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib
import importlib.util
import os
import sys
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any

from .._interrupt import Interrupted
from .messages import Bad

__all__ = ["Trust", "call_factory", "loaded_module"]

#: What ``--trust-factory`` and ``[trust] any`` take to trust every module and path.
ANY = "*"

#: nashseek's own modules that hold no factories: the engine that reads experiment files,
#: runs them and writes their output. A factory builds a game, a law, a plant or constraints.
ENGINE = ("nashseek.experiments", "nashseek.cli", "nashseek.runtime", "nashseek.__main__")
#: The prefix of the names under which modules of an experiment's directories are loaded.
USER_PREFIX = "nashseek_user_"


def _under(module: str, roots: Iterable[str]) -> bool:
    return any(module == root or module.startswith(root + ".") for root in roots)


@dataclass(frozen=True)
class Trust:
    """What an experiment's factories may run beyond nashseek's and its own directory's.

    ``modules``: installed modules (with their submodules) whose callables may be
    factories; ``paths``: directories outside the experiment file's whose modules may be
    (absolute); ``any``: every module and directory.
    """

    modules: frozenset[str] = frozenset()
    paths: tuple[Path, ...] = ()
    any: bool = False

    @classmethod
    def of(cls, names: Iterable[str], base_dir: Path | None = None) -> Trust:
        """From ``--trust-factory`` values: module names (dotted identifiers), directories
        (any other value, such as ``..`` or ``./lib``, relative to ``base_dir``, by default
        the current directory) or ``"*"`` (anything)."""
        modules, paths, anything = set(), [], False
        for name in names:
            if name == ANY:
                anything = True
            elif not all(part.isidentifier() for part in name.split(".")):
                paths.append(
                    (Path.cwd() if base_dir is None else base_dir).joinpath(name).resolve()
                )
            else:
                modules.add(name)
        return cls(frozenset(modules), tuple(paths), anything)

    def __or__(self, other: Trust) -> Trust:
        return Trust(self.modules | other.modules, (*self.paths, *other.paths),
                     self.any or other.any)  # fmt: skip

    def allows_module(self, module: str) -> bool:
        return self.any or _under(module, self.modules)

    def allows_path(self, directory: Path) -> bool:
        return self.any or any(directory == p or directory.is_relative_to(p) for p in self.paths)

    def table(self, used: Iterable[str] = ()) -> dict[str, Any] | None:
        """The ``[trust]`` table that records this trust and the factories' directories
        ``used`` (so that the resolved ``config.toml`` runs from anywhere), or None."""
        paths = sorted({*map(os.fspath, self.paths), *used})
        out: dict[str, Any] = {}
        if self.modules:
            out["factories"] = sorted(self.modules)
        if paths:
            out["paths"] = paths
        if self.any:
            out["any"] = True
        return out or None


@dataclass
class _Loaded:
    module: ModuleType
    stamp: tuple[int, int]


_LOADED: dict[str, _Loaded] = {}


def _stamp(file: Path) -> tuple[int, int]:
    st = file.stat()
    return st.st_mtime_ns, st.st_size


def _unique(anchor: Path) -> str:
    """The module name nashseek gives the module (or package) at ``anchor``."""
    digest = hashlib.sha256(os.fspath(anchor).encode()).hexdigest()[:12]
    stem = anchor.stem if anchor.suffix == ".py" else anchor.name
    return f"{USER_PREFIX}{digest}_{stem}"


def _find(directory: Path, module: str) -> tuple[Path, str] | None:
    """Where ``module`` lies under ``directory``: ``(anchor, dotted rest)`` where the
    anchor is a package directory (``a/`` of ``a.b``, imported with its submodules) or
    the module's own file; None if it does not lie there."""
    parts = module.split(".")
    top = directory / parts[0]
    if len(parts) > 1 and (top / "__init__.py").is_file():
        return top, ".".join(parts[1:])
    base = directory.joinpath(*parts)
    for file in (base.with_name(base.name + ".py"), base / "__init__.py"):
        if file.is_file():
            return file, ""
    return None


def _exec(name: str, file: Path, package: bool) -> ModuleType:
    spec = importlib.util.spec_from_file_location(
        name, file, submodule_search_locations=[os.fspath(file.parent)] if package else None
    )
    assert spec is not None and spec.loader is not None  # (a .py file)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        sys.modules.pop(name, None)
        raise
    return module


def _load(anchor: Path, rest: str) -> ModuleType:
    """The module at ``anchor`` (and ``rest`` below it), loaded from its file; again
    when the file has changed since."""
    package = anchor.is_dir()
    file = anchor / "__init__.py" if package else anchor
    name = _unique(anchor)
    target = file if not rest else _submodule_file(anchor, rest)
    key = f"{name}.{rest}" if rest else name
    stamp = (*_stamp(file), *_stamp(target)) if target is not None else _stamp(file)
    known = _LOADED.get(key)
    if known is not None and known.stamp == stamp and sys.modules.get(key) is known.module:
        return known.module
    for old in [m for m in sys.modules if m == name or m.startswith(name + ".")]:
        del sys.modules[old]
    module = _exec(name, file, package)
    if rest:
        module = importlib.import_module(key)
    _LOADED[key] = _Loaded(module, stamp)  # type: ignore[arg-type]
    return module


def _submodule_file(package: Path, rest: str) -> Path | None:
    base = package.joinpath(*rest.split("."))
    for file in (base.with_name(base.name + ".py"), base / "__init__.py"):
        if file.is_file():
            return file
    return None


def loaded_module(file: str | os.PathLike) -> ModuleType | None:
    """The module nashseek loaded from ``file`` (a factory's module), if it did."""
    anchor = Path(file).resolve()
    module = sys.modules.get(_unique(anchor))
    return module if module is not None and _LOADED.get(_unique(anchor)) else None


@contextlib.contextmanager
def _running_user_code(directory: Path) -> Iterator[None]:
    """``directory`` first on ``sys.path``, and the working directory restored after."""
    entry, cwd = os.fspath(directory), os.getcwd()
    sys.path.insert(0, entry)
    try:
        yield
    finally:
        with contextlib.suppress(ValueError):
            sys.path.remove(entry)
        if os.getcwd() != cwd:
            os.chdir(cwd)


def _refused(table: str, factory: str, directory: Path) -> Bad:
    module = factory.partition(":")[0]
    top = module.split(".")[0]
    if top in sys.stdlib_module_names:
        what = "a module of the Python standard library"
    elif importlib.util.find_spec(top) is None:
        return Bad(
            f"{table}.factory",
            f"cannot import {factory!r}: no module {module!r} under {os.fspath(directory)!r} "
            "(the experiment's directory, or its path) and none installed",
        )
    else:
        what = "an installed module"
    return Bad(
        f"{table}.factory",
        f"{module!r} is {what}, not nashseek's nor under the experiment's directory; a "
        f"factory runs as code, so it must be trusted: pass --trust-factory {top} or write "
        f'[trust] factories = ["{top}"] in the file',
    )


def _module_of(table: str, factory: str, directory: Path, base_dir: Path, trust: Trust):
    """The factory's module (imported or loaded from its file) and the directory it came
    from (None for an installed module)."""
    module_name = factory.partition(":")[0]
    if module_name.split(".")[0] == "nashseek":
        return importlib.import_module(module_name), None
    found = _find(directory, module_name)
    if found is None:
        if not trust.allows_module(module_name):
            raise _refused(table, factory, directory)
        return importlib.import_module(module_name), None
    if not (directory == base_dir or directory.is_relative_to(base_dir)):
        if not trust.allows_path(directory):
            raise Bad(
                f"{table}.path",
                f"{os.fspath(directory)!r} is outside the experiment's directory "
                f"{os.fspath(base_dir)!r}; its modules run as code, so it must be trusted: "
                f"write [trust] paths = [{os.fspath(directory)!r}] in the file, or pass "
                f"--trust-factory {os.fspath(directory)}",
            )
    real = found[0].resolve()  # (a symbolic link counts as where it points)
    if not _inside(real.parent if real.is_file() else real, base_dir, trust):
        raise Bad(
            f"{table}.factory",
            f"{os.fspath(found[0])!r} is a link to {os.fspath(real)!r}, outside the "
            f"experiment's directory {os.fspath(base_dir)!r}; its code must be trusted: write "
            f"[trust] paths = [{os.fspath(real.parent)!r}] in the file, or pass "
            f"--trust-factory {os.fspath(real.parent)}",
        )
    return _load(*found), directory


def _inside(directory: Path, base_dir: Path, trust: Trust) -> bool:
    return (
        directory == base_dir or directory.is_relative_to(base_dir) or trust.allows_path(directory)
    )


def _home(obj: Any) -> str:
    """The module that defines ``obj``: a function's, a class's or a method's own, a
    partial's function's, else its type's."""
    while isinstance(obj, functools.partial):
        obj = obj.func
    module = getattr(obj, "__module__", None)
    return module if isinstance(module, str) else type(obj).__module__


def _check_home(table: str, factory: str, make: Any, base_dir: Path, trust: Trust) -> None:
    """Refuse a callable whose own module the trust does not allow, or nashseek's engine."""
    home = _home(make)
    if _under(home, ENGINE):
        raise Bad(
            f"{table}.factory",
            f"{factory!r} is part of nashseek's engine ({home}), not a factory: a factory "
            "returns a game, a law, a plant or constraints (e.g. nashseek.games:Cournot, "
            "nashseek.laws:observer_based, or a function of a module beside the file)",
        )
    if _under(home, ["nashseek"]) or trust.allows_module(home):
        return
    # a module of the experiment's own (loaded by nashseek, or one that it imports from
    # beside it): where its file really is decides
    file = getattr(sys.modules.get(home), "__file__", None)
    if file is not None:
        where = Path(file).resolve()
        installed = {"site-packages", "dist-packages"} & set(where.parts)
        if not installed and _inside(where.parent, base_dir, trust):
            return
    top = home.split(".")[0]
    what = "the Python standard library" if top in sys.stdlib_module_names else "elsewhere"
    name = getattr(make, "__qualname__", None) or type(make).__name__
    raise Bad(
        f"{table}.factory",
        f"{factory!r} is {name!r}, defined from {home!r} ({what}), not nashseek's nor the "
        f"experiment's own; a factory runs as code, so it must be trusted: pass "
        f'--trust-factory {top} or write [trust] factories = ["{top}"] in the file',
    )


def _user_error(err: BaseException, doing: str) -> str:
    if isinstance(err, SystemExit):
        return f"{doing} called sys.exit({err.code!r}) (raised SystemExit)"
    return f"{doing} raised {type(err).__name__}: {err}"


def _attribute(module: ModuleType, factory: str, table: str, what: str) -> Callable[..., Any]:
    obj: Any = module
    attr = factory.partition(":")[2]
    for part in attr.split("."):
        if not hasattr(obj, part):
            name = factory.partition(":")[0] if obj is module else getattr(obj, "__name__", attr)
            raise Bad(f"{table}.factory", f"{name!r} has no attribute {part!r} (from {factory!r})")
        obj = getattr(obj, part)
        if isinstance(obj, ModuleType):
            raise Bad(
                f"{table}.factory",
                f"{factory!r} goes through the module {obj.__name__!r}: name a callable "
                f"of the module that defines it ({obj.__name__}:NAME), which is then "
                "checked against the trust",
            )
    if not callable(obj):
        raise Bad(
            f"{table}.factory",
            f"{factory!r} is not callable (it is a "
            f"{type(obj).__name__}); name a function or class that returns {what}",
        )
    return obj


@dataclass
class Factory:
    """A factory call: the table it is in, ``"module:callable"``, its ``args`` and ``path``."""

    table: str
    factory: str
    args: dict[str, Any] = field(default_factory=dict)
    path: str | None = None


def call_factory(call: Factory, base_dir: Path, trust: Trust, what: str) -> tuple[Any, str | None]:
    """What ``factory(**args)`` returns, and the directory its module came from (None for
    nashseek's or an installed module). ``what`` names the object it must return."""
    table, factory = call.table, call.factory
    base_dir = base_dir.resolve()
    directory = (base_dir if call.path is None else base_dir / call.path).resolve()
    with _running_user_code(directory):
        try:
            module, used = _module_of(table, factory, directory, base_dir, trust)
        except (Bad, KeyboardInterrupt, Interrupted):
            raise
        except ModuleNotFoundError as err:
            raise Bad(f"{table}.factory", f"cannot import {factory!r}: {err}") from None
        except BaseException as err:
            module_name = factory.partition(":")[0]
            raise Bad(
                f"{table}.factory", _user_error(err, f"importing module {module_name!r}")
            ) from None
        make = _attribute(module, factory, table, what)
        _check_home(table, factory, make, base_dir, trust)
        try:
            obj = make(**call.args)
        except (KeyboardInterrupt, Interrupted):
            raise
        except (TypeError, ValueError) as err:
            raise Bad(f"{table}.args", f"{factory}(**args) failed: {err}") from None
        except BaseException as err:
            raise Bad(f"{table}.factory", _user_error(err, f"{factory}(**args)")) from None
    return obj, None if used is None else os.fspath(used)
