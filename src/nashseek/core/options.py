"""One vocabulary for every entry point: what to save, and progress.

:class:`Save` says what a run keeps and :func:`progress_meter` turns the one ``progress``
argument into a diffrax progress meter. :func:`~nashseek.solve`, :func:`~nashseek.simulate`,
:func:`~nashseek.simulate_batch` and the TOML experiments all read them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import diffrax
import numpy as np

from ..errors import InputError

__all__ = ["Save", "progress_meter", "AUTO_SAVE_LIMIT"]

#: Estimator-state numbers (members × times × states) above which ``Save(states=None)``
#: (automatic) keeps only the signals: 10⁶ numbers, 8 MB (the paper's example saves 5·10⁴).
AUTO_SAVE_LIMIT = 10**6

#: The short names of :class:`Save`, accepted wherever a ``save`` is.
SAVE_NAMES = ("auto", "all", "signals", "trajectories", "plant", "final")


@dataclass(frozen=True)
class Save:
    """What a run keeps.

    Parameters
    ----------
    states
        Whether to keep the estimator states (``xbar``, ``vbar``, ``xhat``, ``z``, ...)
        at the saved times: True, False, or None (automatic: kept where they take at
        most 10⁶ numbers, 8 MB, over every member and saved time, so that a large
        network keeps its estimate matrices only when asked).
    trajectories
        Whether to keep the trajectories (``x``, ``v``, the inputs and signals) at every
        saved time; False keeps the final state only (``final_x``, ``final_v``), for
        batches too large to hold.
    signals
        Whether to keep the signals with the trajectories: the inputs ``u`` and
        ``u_applied``, the velocity estimate ``w_hat`` and the parts' own signals (the
        filter output ``y``, the consensus error). False keeps ``x`` and ``v`` alone (and
        no estimator states): the saved outputs are then not computed at all, which makes
        the compiled solve smaller and faster to build (what ``nashseek reproduce`` needs).

    Notes
    -----
    Every ``save=`` also takes a short name: ``"auto"`` (``Save()``), ``"all"``
    (``Save(states=True)``), ``"signals"`` and ``"trajectories"`` (``Save(states=False)``),
    ``"plant"`` (``Save(states=False, signals=False)``: ``x`` and ``v`` only) and
    ``"final"`` (``Save(states=False, trajectories=False)``).
    """

    states: bool | None = None
    trajectories: bool = True
    signals: bool = True

    def __post_init__(self) -> None:
        if self.states is not None and not isinstance(self.states, bool | np.bool_):
            raise InputError(f"Save(states=...) must be True, False or None, got {self.states!r}")
        if not isinstance(self.trajectories, bool | np.bool_):
            raise InputError(
                f"Save(trajectories=...) must be True or False, got {self.trajectories!r}"
            )
        if not isinstance(self.signals, bool | np.bool_):
            raise InputError(f"Save(signals=...) must be True or False, got {self.signals!r}")
        if not self.signals and self.states:
            raise InputError(
                "Save(signals=False) keeps x and v alone: the estimator states are not kept "
                "either, so give states=False (or leave it out)"
            )

    @classmethod
    def of(cls, value: Any, *, name: str = "save") -> Save:
        """A :class:`Save` from a ``Save``, None (the default) or a short name."""
        if isinstance(value, Save):
            return value
        if value is None:
            return cls()
        if isinstance(value, str) and value in SAVE_NAMES:
            return {
                "auto": cls(),
                "all": cls(states=True),
                "signals": cls(states=False),
                "trajectories": cls(states=False),
                "plant": cls(states=False, signals=False),
                "final": cls(states=False, trajectories=False),
            }[value]
        raise InputError(
            f"{name} must be an ns.Save(states=..., trajectories=...) or one of "
            f"{', '.join(repr(s) for s in SAVE_NAMES)}, got {value!r}"
        )

    def resolve(self, estimate_numbers: int) -> Save:
        """This save with ``states`` decided: automatic keeps the estimator states where
        they take at most :data:`AUTO_SAVE_LIMIT` numbers."""
        if self.states is not None:
            return self
        keep = self.signals and estimate_numbers <= AUTO_SAVE_LIMIT
        return Save(states=keep, trajectories=self.trajectories, signals=self.signals)

    @property
    def core(self) -> str:
        """What :func:`~nashseek.solve` saves (``"all"``, ``"signals"`` or ``"plant"``)."""
        return "all" if self.states else ("signals" if self.signals else "plant")

    @property
    def name(self) -> str:
        """The short name of a resolved save (what ``result.stats["save"]`` records)."""
        if not self.trajectories:
            return "final"
        return self.core


def progress_meter(progress: Any, *, name: str = "progress") -> diffrax.AbstractProgressMeter:
    """The diffrax progress meter of ``progress``: False or None (none), True (a tqdm bar)
    or a diffrax progress meter (used as it is)."""
    if progress is None or (isinstance(progress, bool | np.bool_) and not progress):
        return diffrax.NoProgressMeter()
    if isinstance(progress, bool | np.bool_):
        return diffrax.TqdmProgressMeter()
    if isinstance(progress, diffrax.AbstractProgressMeter):
        return progress
    raise InputError(
        f"{name} must be True, False or a diffrax progress meter (e.g. "
        f"diffrax.TextProgressMeter()), got {progress!r}"
    )
