"""Laws run on robot players: any law with an input map between it and the plant
(:mod:`nashseek.laws.input_map`, which describes the maps and their equations)."""

from __future__ import annotations

from typing import Any

import equinox as eqx

from ..errors import InputError
from ._law import SeekingLaw
from .input_map import AbstractInputMap, ComputedTorque, GravityCompensation

__all__ = ["with_input_map", "computed_torque", "passivity_based"]


def with_input_map(law: Any, input_map: AbstractInputMap) -> Any:
    """``law`` with ``input_map`` between it and the plant (any law, one's own included)."""
    if not isinstance(law, SeekingLaw):
        raise InputError(f"law must be a seeking law, got {type(law).__name__}")
    if not isinstance(input_map, AbstractInputMap):
        raise InputError(
            "input_map must be an instance of a subclass of ns.laws.AbstractInputMap, got "
            f"{type(input_map).__name__}"
        )
    return eqx.tree_at(lambda lw: lw.input_map, law, input_map)


def computed_torque(law: Any, model: Any = None) -> Any:
    """``law`` run on robot players by certainty-equivalent computed torque
    (:class:`ComputedTorque`): ``τ_i = M_i(q_i) u_i + C_i(q_i, ŵ_i) ŵ_i + G_i(q_i)``, where
    ``u_i`` is the law's command and ``ŵ_i`` its own velocity estimate.

    ``model`` is the controller's model of the plants, given as ``plants=`` is (one plant,
    or one per player); None (the default) uses the plants themselves (an exact model).
    """
    return with_input_map(law, ComputedTorque(model))


def passivity_based(law: Any, model: Any = None) -> Any:
    """``law`` run on robot players with gravity compensation alone
    (:class:`GravityCompensation`): ``τ_i = G_i(q_i) + u_i``, no model inversion. With
    :func:`~nashseek.filter_based` or :func:`~nashseek.distributed_filter_based` it is the
    velocity-free passivity-based law ``τ_i = G_i(q_i) - k1 (∂_i f_i(ξ_i) + ϑ_i)`` with the
    filter's dirty derivative ``ϑ_i`` of ``q_i``; ``model`` as for :func:`computed_torque`.
    """
    return with_input_map(law, GravityCompensation(model))
