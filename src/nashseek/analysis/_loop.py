"""The one loop description of the analysis: what :func:`nashseek.simulate` takes.

Every function of :mod:`nashseek.analysis` that studies a closed loop builds it here, from
the same arguments as :func:`~nashseek.simulate` (``game, law, graph`` and the keywords
``plants=``, ``measurement=``, ``actuator=``), or takes a prebuilt
:class:`~nashseek.ClosedLoop` (``ns.closed_loop(...)``) in place of the game, with no law
or graph beside it. Constraints come with the law (``ns.with_constraints``).

What each option does to a linearisation at the rest point:

- ``plants``: first-order players have no velocity state (their entries are frozen and
  left out of the spectrum); a plant of one's own enters with its own Jacobian.
- ``measurement``: white noise has no drift, so the linearisation is the noiseless one;
  coloured noise adds its filter's states, which decay at ``1/tau`` (their eigenvalues
  join the spectrum).
- ``actuator``: a saturation is the identity near ``u = 0`` (the rest point's input), so
  the linearisation is the unsaturated one; a user's actuator enters with its own
  derivative there.
"""

from __future__ import annotations

from typing import Any

import equinox as eqx

from ..core.closed_loop import ClosedLoop, closed_loop
from ..errors import InputError
from ..models.actuator import IdealActuator
from ..models.measurement import ExactMeasurement, WhiteNoise
from ..models.network import AbstractNetwork

__all__ = ["analysis_loop", "gains_loop", "is_plain"]


def analysis_loop(
    game: Any,
    law: Any = None,
    graph: Any = None,
    *,
    plants: Any = None,
    measurement: Any = None,
    actuator: Any = None,
    network: AbstractNetwork | None = None,
) -> ClosedLoop:
    """The closed loop an analysis studies: ``ns.closed_loop(game, law, graph, plants=,
    measurement=, actuator=)``, or ``game`` itself where it is a prebuilt
    :class:`~nashseek.ClosedLoop` (then nothing else may be given). ``network`` is the
    analysis' own (``max_delay`` puts its delay there)."""
    if isinstance(game, ClosedLoop):
        given = {
            "law": law, "graph": graph, "plants": plants, "measurement": measurement,
            "actuator": actuator,
        }  # fmt: skip
        extra = [name for name, value in given.items() if value is not None]
        if extra:
            raise InputError(
                f"{', '.join(extra)}: a prebuilt ClosedLoop carries its own law, graph, "
                "plants, measurement and actuator; pass the loop alone, or the game with "
                "these instead of the loop"
            )
        if network is not None:
            return eqx.tree_at(lambda lp: lp.network, game, network)
        return game
    if law is None:
        raise InputError(
            "law is required (a SeekingLaw), unless the first argument is a prebuilt ns.ClosedLoop"
        )
    return closed_loop(
        game, law, graph, plants=plants, measurement=measurement, actuator=actuator,
        network=network,
    )  # fmt: skip


def gains_loop(
    game: Any, law: Any, graph: Any, *, plants: Any, measurement: Any, actuator: Any, name: str
) -> ClosedLoop:
    """The loop of a function that varies the gains of a law it builds itself (``tune``,
    ``stability_map``): the same keywords, but no prebuilt loop, whose law is fixed."""
    if isinstance(game, ClosedLoop):
        raise InputError(
            f"game: {name} varies the gains of the law it is given (by name, spec or "
            "instance), so it takes the game, the law and the graph, with plants=, "
            "measurement= and actuator=, rather than a prebuilt ClosedLoop"
        )
    return analysis_loop(
        game, law, graph, plants=plants, measurement=measurement, actuator=actuator
    )


def is_plain(loop: ClosedLoop) -> bool:
    """Whether the loop's measurement and actuator change nothing in its linearisation by
    construction (exact or white-noise measurement, ideal actuator), so that the
    closed-form spectra of the paper's laws apply."""
    return isinstance(loop.measurement, ExactMeasurement | WhiteNoise) and isinstance(
        loop.actuator, IdealActuator
    )
