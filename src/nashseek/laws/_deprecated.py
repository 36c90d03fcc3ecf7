"""The 0.2 form of a part's abilities, kept working for one release.

Until 0.3 a law part announced what it could do by overriding a method on the plain
base class; now it subclasses an ability class (``nashseek.laws._base``).
"""

from __future__ import annotations

import abc
import sys
import warnings
from pathlib import Path
from types import FrameType
from typing import Any

__all__ = ["adopt_old_api", "AdoptsOldParts"]

#: the classes of the old form each ability has adopted
_ADOPTED: dict[type, set[type]] = {}


class AdoptsOldParts:
    """Mixin of an ability class (first among its bases, ahead of ``collections.abc.Hashable``
    that equinox modules inherit): a part of the old form that implements the ability
    counts as a subclass. (Equinox forbids ``ABCMeta.register``; the documented hook of
    :class:`abc.ABCMeta` does the same.)"""

    @classmethod
    def __subclasshook__(cls, subclass: type) -> Any:
        adopted = _ADOPTED.get(cls)
        if adopted and any(k in adopted for k in subclass.__mro__):
            return True
        return NotImplemented


def adopt_old_api(cls: type, abilities: list) -> None:
    """Treat a part written against the 0.2 API as a subclass of the ability it implements.

    Until 0.3 a part announced a stiff linear part by overriding ``linear_factors``, a
    structured spectrum by overriding ``characteristic_polynomials`` and a sampled-data
    form by overriding ``sampled_step``, all on the plain base class. Such a part is
    counted as a (virtual) subclass of the ability, given the ability's defaults it
    lacks, and warned about; it works as before for one release.
    """
    for ability, method, defaults in abilities:
        # (ability in __mro__, not issubclass: the check would be cached as a no)
        if method not in cls.__dict__ or ability in cls.__mro__:
            continue
        _ADOPTED.setdefault(ability, set()).add(cls)
        for name, default in defaults.items():
            if not hasattr(cls, name):
                setattr(cls, name, default)
        warnings.warn(
            f"{cls.__name__} overrides {method} on a plain {cls.__mro__[1].__name__}: subclass "
            f"nashseek.laws.{ability.__name__} instead (it says what to implement). The old "
            "form is deprecated and will stop working in nashseek 0.4",
            DeprecationWarning,
            stacklevel=_outside_stacklevel(),
        )


def _outside_stacklevel() -> int:
    """The ``stacklevel`` (for a warning raised by this function's caller) of the first
    frame outside nashseek's law bases, equinox and ``abc``: the class statement that
    defined the part."""
    here = Path(__file__).parent
    frame: FrameType | None = sys._getframe(1)
    level = 1
    while frame is not None:
        name = frame.f_code.co_filename
        internal = Path(name).parent == here and Path(name).name in _INTERNAL
        if not internal and "equinox" not in name and name not in _ABC:
            return level
        frame, level = frame.f_back, level + 1
    return 2


#: the modules of this package that run while a part's class is created
_INTERNAL = ("_base.py", "_deprecated.py")
#: ``abc``'s frames (frozen in the standard build)
_ABC = ("<frozen abc>", abc.__file__)
