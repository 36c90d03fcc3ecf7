"""Default gains of each law kind: the ``nashseek reproduce`` defaults.

They were chosen for the paper's example (rationale in
:mod:`nashseek.experiments.paper` and the README) and serve as starting points
for :func:`nashseek.analysis.tune` and :func:`nashseek.analysis.stability_map`.
"""

from __future__ import annotations

from collections.abc import Mapping

from ..errors import InputError

__all__ = ["DEFAULT_GAINS", "gains_for"]

#: Default gains per law kind (the paper's gain names).
DEFAULT_GAINS: dict[str, dict[str, float]] = {
    "observer": {"k1": 4.0, "k2": 10.0, "k3": 20.0},
    "filter": {"k1": 4.0, "k2": 40.0},
    "distributed_observer": {"k1": 4.0, "k2": 10.0, "k3": 20.0, "k4": 200.0},
    "distributed_filter": {"k1": 4.0, "k2": 40.0, "k3": 200.0},
    "velocity_feedback": {"k1": 4.0},
}


def gains_for(
    kind: str, overrides: Mapping[str, float] | None = None, *, name: str = "gains"
) -> dict[str, float]:
    """The default gains of ``kind`` updated by ``overrides``.

    Raises :class:`~nashseek.errors.InputError` for an unknown kind or gain
    name; ``name`` is the argument the overrides came from, for the message.
    """
    if kind not in DEFAULT_GAINS:
        raise InputError(f"kind must be one of {sorted(DEFAULT_GAINS)}, got {kind!r}")
    out = dict(DEFAULT_GAINS[kind])
    unknown = set(overrides or {}) - set(out)
    if unknown:
        raise InputError(
            f"{name} names unknown gain(s) {sorted(unknown)}; {kind} has {sorted(out)}"
        )
    out.update(overrides or {})
    return out
