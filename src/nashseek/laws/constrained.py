"""Seeking under shared affine constraints: dual dynamics around any law.

A :class:`~nashseek.LinearConstraints` ``A x ≤ b`` couples the players' actions, and the
point to seek is the variational generalized Nash equilibrium (GNE): ``P(x) + Aᵀλ = 0``
with one multiplier vector ``λ ≥ 0`` shared by every player, ``A x ≤ b`` and
``λᵀ(b - A x) = 0`` (:func:`~nashseek.generalized_nash_equilibrium`).

:func:`with_constraints` wraps the gradient part of any seeking law. Player ``i`` adds
``A_iᵀ λ`` to its partial gradient, so the law commands

.. math:: u_i = -k_1 \\left( \\frac{\\partial f_i}{\\partial x_i}(\\xi_i) + A_i^\\top λ_i
          + \\hat w_i \\right),

velocity-free as before (``A_i`` are the columns of ``A`` of player ``i``'s actions), and
the multipliers follow projected dual dynamics. Two kinds of multiplier part:

- :class:`SharedMultipliers`: one coordinator holds ``λ`` and measures the whole
  residual, ``λ' = k_d Π_λ(A x - b)``;
- :class:`MultiplierConsensus`: each player keeps its own copy ``λ_i`` and only its own
  share of the constraint, ``A_i x_i ≤ b_i`` with ``b_i = b / N``, and the copies agree
  by consensus over the communication graph, after Bianchi and Grammatico (continuous-time
  distributed GNE seeking, arXiv:1910.11608 and arXiv:1911.12266):

  .. math::

      \\dot λ_i = k_d\\, Π_{λ_i}\\Big( A_i x_i - b_i - k_c \\sum_j a_{ij} (λ_i - λ_j)
                 - (B σ)_i \\Big), \\qquad \\dot σ = k_d\\, B^\\top λ .

  ``B`` is the incidence matrix of a spanning tree of the graph (edge ``e = (j, p)``,
  child and parent, held by the child): at rest ``Bᵀλ = 0`` makes the copies equal, and
  summing the ``λ`` equations (``1ᵀB = 0``) gives ``A x = b`` on the active constraints.
  Bianchi and Grammatico keep ``σ`` on the nodes with the Laplacian in place of ``B``;
  that form conserves ``Σ σ_i`` and adds one zero eigenvalue per constraint, while on the
  ``N - 1`` tree edges the rest point is isolated and the linearisation exact. No player
  needs the whole of ``A x``: player ``i`` reads its own actions, its neighbours' ``λ_j``
  and the ``σ`` of its tree edges.

``Π_λ(g)`` is the projection onto the tangent cone of ``λ ≥ 0``: ``g`` where ``λ > 0`` or
``g > 0``, else 0. A solver's step can leave ``λ`` a rounding error below zero, so the law
reads ``max(λ, 0)``.

The rest point is the variational GNE (:meth:`~AbstractMultipliers.rest_actions`). A
multiplier of an inactive constraint rests on ``λ = 0`` with a strictly negative
projected argument and stays there under small perturbations: the analysis removes it
(:meth:`~AbstractMultipliers.frozen`), so that :func:`~nashseek.analysis.spectral_abscissa`
is the exact local rate on the active set (exact for quadratic games, as long as the
active constraints' multipliers are positive). No theorem of the paper covers these laws;
their gains are checked with the analysis. In sampled-data control the inner part takes its
own step and the multipliers the default form of :mod:`nashseek.laws._held` (Runge-Kutta
substeps of the projected dynamics, each player's copy with its neighbours' held).
"""

from __future__ import annotations

import abc
from typing import Any, ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._validation import check_gain
from ..domain.constraints import (
    LinearConstraints,
    generalized_nash_equilibrium,
    rest_multipliers,
    slack_rows,
)
from ..domain.graph import Graph
from ..errors import GraphError, InputError
from ._base import AbstractGradientInformation, replace_gain
from ._binding import AbstractBindingGradientInformation, Tree, spanning_tree
from ._held import COORDINATOR, check_row_owners, held_step
from ._law import SeekingLaw

__all__ = [
    "AbstractMultipliers",
    "SharedMultipliers",
    "MultiplierConsensus",
    "with_constraints",
]

_OWN = ("lam", "sigma")


def _project(lam: jax.Array, g: jax.Array) -> jax.Array:
    """``Π_λ(g)``: the tangent cone of ``λ ≥ 0`` at ``λ``."""
    return jnp.where((lam > 0) | (g > 0), g, 0.0)


class AbstractMultipliers(AbstractBindingGradientInformation):
    """A gradient part ``inner`` with shared constraints' multipliers added.

    Subclasses implement the multipliers' layout and dynamics: :meth:`multiplier_term`,
    :meth:`dual_init`, :meth:`dual_rhs` and :meth:`dual_rest`.
    """

    inner: AbstractGradientInformation
    constraints: LinearConstraints
    dual_gain: jax.Array
    dual_label: str = eqx.field(static=True)
    #: the gains (by label) given as ``"auto"``: chosen when the loop is built
    auto: tuple[str, ...] = eqx.field(static=True)

    uses_true_actions: ClassVar[bool] = False
    #: the ranges ``"auto"`` searches: the multipliers' rate and the copies' agreement
    AUTO_RANGES: ClassVar[dict[str, tuple[float, float]]] = {
        "dual_gain": (1e-2, 1e2),
        "consensus_gain": (1e-1, 1e2),
    }

    # -- what the wrapped part is ------------------------------------------
    @property
    def requires_graph(self) -> bool:  # type: ignore[override]
        return self.inner.requires_graph

    @property
    def anchors_own_estimate(self) -> bool:  # type: ignore[override]
        return self.inner.anchors_own_estimate

    @property
    def uses_gradients(self) -> bool:  # type: ignore[override]
        return self.inner.uses_gradients

    @property
    def own_states(self) -> tuple[str, ...]:
        return ("lam",)

    #: the multipliers' states that a player sends its neighbours (see ``broadcasts``)
    dual_broadcasts: ClassVar[tuple[str, ...]] = ()

    @property
    def state_names(self) -> tuple[str, ...]:  # type: ignore[override]
        return self.inner.state_names + self.own_states

    @property
    def signal_names(self) -> tuple[str, ...]:  # type: ignore[override]
        return self.inner.signal_names + ("constraint_violation",)

    def _inner(self, state: dict[str, Any]) -> dict[str, Any]:
        return {k: v for k, v in state.items() if k not in _OWN}

    def _own(self, state: dict[str, Any]) -> dict[str, Any]:
        return {k: state[k] for k in self.own_states}

    # -- gains ---------------------------------------------------------------
    def gains(self):
        return {**self.inner.gains(), self.dual_label: self.dual_gain}

    def with_gains(self, gains):
        new = eqx.tree_at(lambda p: p.inner, self, self.inner.with_gains(gains))
        new = replace_gain(new, "dual_gain", self.dual_label, gains)
        if any(label in gains for label in self.auto):  # (a number given: chosen no more)
            new = new.with_auto(tuple(a for a in self.auto if a not in gains))
        return new

    @abc.abstractmethod
    def with_auto(self, auto: tuple[str, ...]) -> AbstractMultipliers:
        """A copy whose gains left to ``"auto"`` are ``auto`` (labels)."""

    def auto_gains(self):
        fields = {self.dual_label: "dual_gain", **self._labels()}
        return {label: self.AUTO_RANGES[fields[label]] for label in self.auto}

    def _labels(self) -> dict[str, str]:
        """The labels of the gains beyond ``dual_gain``, with their fields."""
        return {}

    # -- the part ------------------------------------------------------------
    def bind(self, game, graph):
        self.constraints.check_game(game)
        inner = self.inner
        if isinstance(inner, AbstractBindingGradientInformation):
            inner = inner.bind(game, graph)
        return eqx.tree_at(lambda p: p.inner, self, inner)

    def init(self, x0, game):
        return {**self.inner.init(x0, game), **self.dual_init(x0, game)}

    def row_owners(self, game):
        return {**self.inner.row_owners(game), **self.dual_owners(game)}

    def broadcasts(self):
        return self.inner.broadcasts() + self.dual_broadcasts

    def held_step(self, t, state, x, game, graph, dt):
        # the multipliers read the held actions and their own states, never the inner
        # part's: the inner part takes its own step (exact for the consensus of eq. dd3)
        # and the multipliers the default form, each player's rows with the others held
        own = self._own(state)
        owners = None
        if self.requires_graph:
            owners = check_row_owners(
                type(self).__name__, self.dual_owners(game), own, game.n_players
            )
        moved = held_step(
            lambda tau, s: self.dual_rhs(s, x, game, graph),
            t,
            own,
            dt,
            owners=owners,
            affine=False,
            substep=self.sampled_substep,
        )
        return {**self.inner.held_step(t, self._inner(state), x, game, graph, dt), **moved}

    def equilibrium(self, x_star, game):
        lam = rest_multipliers(game, self.constraints, np.asarray(x_star, dtype=float))
        own = self.dual_rest(np.asarray(x_star, dtype=float), lam, game)
        return {**self.inner.equilibrium(x_star, game), **own}

    def gradient(self, t, state, x, game):
        lam = jnp.maximum(state["lam"], 0.0)
        return self.inner.gradient(t, self._inner(state), x, game) + self.multiplier_term(
            lam, game
        )

    def reads_measurement_affinely(self, game):
        return False  # (the projection of the dual dynamics is not affine in x)

    def rhs(self, t, state, x, game, graph):
        inner = self.inner.rhs(t, self._inner(state), x, game, graph)
        return {**inner, **self.dual_rhs(self._own(state), x, game, graph)}

    def signals(self, t, state, x):
        out = self.inner.signals(t, self._inner(state), x)
        excess = self.constraints.residual(x)
        return {**out, "constraint_violation": jnp.maximum(jnp.max(excess), 0.0)}

    def to_errors(self, state, x):
        return {**self.inner.to_errors(self._inner(state), x), **self._own(state)}

    def from_errors(self, errors, x):
        return {**self.inner.from_errors(self._inner(errors), x), **self._own(errors)}

    def rest_actions(self, game):
        return generalized_nash_equilibrium(game, self.constraints).x

    def baseline(self):
        return self.inner

    def frozen(self, state, x, game):
        inactive = slack_rows(self.constraints, np.asarray(x, dtype=float))
        inactive &= np.all(np.atleast_2d(np.asarray(state["lam"])) == 0.0, axis=0)
        return self.frozen_own(inactive, state)

    # -- what a kind of multipliers implements ---------------------------------
    @abc.abstractmethod
    def multiplier_term(self, lam: jax.Array, game: Any) -> jax.Array:
        """``[A_iᵀ λ_i]_i``, shape ``(n,)``, from the multipliers (made non-negative)."""

    @abc.abstractmethod
    def dual_init(self, x0: Any, game: Any) -> dict[str, jax.Array]:
        """The multipliers' initial state (zeros)."""

    @abc.abstractmethod
    def dual_owners(self, game: Any) -> dict[str, np.ndarray]:
        """Who holds each row of the multipliers' states (see
        :meth:`~nashseek.laws.AbstractGradientInformation.row_owners`)."""

    @abc.abstractmethod
    def dual_rhs(self, own: dict, x: Any, game: Any, graph: Any) -> dict[str, jax.Array]:
        """The multipliers' projected dynamics."""

    @abc.abstractmethod
    def dual_rest(self, x_star: np.ndarray, lam: np.ndarray, game: Any) -> dict[str, Any]:
        """The multipliers' state at the rest point ``x*`` with shared multipliers ``λ``."""

    @abc.abstractmethod
    def frozen_own(self, inactive: np.ndarray, state: dict) -> dict[str, np.ndarray]:
        """The frozen entries of the multipliers' states for the inactive constraints."""


class SharedMultipliers(AbstractMultipliers):
    """One multiplier vector ``λ ∈ R^m`` held by a coordinator that measures ``A x - b``:
    ``λ' = k_d Π_λ(A x - b)``, and player ``i`` adds ``A_iᵀ λ`` (a primal-dual law).

    Parameters
    ----------
    inner
        The law's gradient part (:class:`~nashseek.laws.FullInformation`, a consensus).
    constraints
        The shared constraints.
    dual_gain
        ``k_d``, named ``dual_label`` among the law's gains.
    """

    def __init__(self, inner, constraints, dual_gain, *, dual_label="k_dual", auto=None):
        _check_parts(inner, constraints)
        self.inner = inner
        self.constraints = constraints
        self.dual_label = _check_label("dual_label", dual_label)
        self.auto = (dual_label,) if _is_auto(dual_gain) else tuple(auto or ())
        self.dual_gain = check_gain(dual_label, AUTO_START if self.auto else dual_gain)

    def with_auto(self, auto):
        return SharedMultipliers(self.inner, self.constraints, self.dual_gain,
                                 dual_label=self.dual_label, auto=auto)  # fmt: skip

    def multiplier_term(self, lam, game):
        return self.constraints.A.T @ lam

    def dual_init(self, x0, game):
        return {"lam": jnp.zeros(self.constraints.n_constraints, dtype=x0.dtype)}

    def dual_owners(self, game):
        # the coordinator's, no player's
        return {"lam": np.full(self.constraints.n_constraints, COORDINATOR)}

    def dual_rhs(self, own, x, game, graph):
        g = self.constraints.residual(x)
        return {"lam": self.dual_gain * _project(own["lam"], g)}

    def dual_rest(self, x_star, lam, game):
        return {"lam": jnp.asarray(lam)}

    def frozen_own(self, inactive, state):
        return {"lam": inactive.copy()}


class MultiplierConsensus(AbstractMultipliers):
    """A copy ``λ_i`` of the multipliers per player, with its share of the constraint,
    agreeing by consensus (after Bianchi and Grammatico; see the module docstring).

    Parameters
    ----------
    inner
        The law's gradient part (the consensus of eq. dd3 for the distributed laws).
    constraints
        The shared constraints.
    dual_gain
        ``k_d``, named ``dual_label``.
    consensus_gain
        ``k_c``, the weight of the copies' agreement, named ``consensus_label``.
    tree
        The spanning tree's ``(child, parent)`` edges: set by :meth:`bind` when the loop
        is built; leave it None.
    """

    consensus_gain: jax.Array
    consensus_label: str = eqx.field(static=True)
    tree: Tree | None = eqx.field(static=True, default=None)

    def __init__(
        self,
        inner,
        constraints,
        dual_gain,
        consensus_gain,
        *,
        dual_label="k_dual",
        consensus_label="k_agree",
        tree=None,
        auto=None,
    ):
        _check_parts(inner, constraints)
        self.inner = inner
        self.constraints = constraints
        self.dual_label = _check_label("dual_label", dual_label)
        self.consensus_label = _check_label("consensus_label", consensus_label)
        if self.consensus_label == self.dual_label:
            raise InputError(
                f"consensus_label must differ from dual_label ({dual_label!r}): both name gains"
            )
        given = {dual_label: dual_gain, consensus_label: consensus_gain}
        self.auto = tuple(label for label, v in given.items() if _is_auto(v)) or tuple(auto or ())
        start = {label: AUTO_START if label in self.auto else v for label, v in given.items()}
        self.dual_gain = check_gain(dual_label, start[dual_label])
        self.consensus_gain = check_gain(consensus_label, start[consensus_label])
        self.tree = tree

    @property
    def requires_graph(self) -> bool:  # type: ignore[override]
        return True

    @property
    def own_states(self) -> tuple[str, ...]:
        return ("lam", "sigma")

    def gains(self):
        return {**super().gains(), self.consensus_label: self.consensus_gain}

    def with_gains(self, gains):
        new = super().with_gains(gains)
        return replace_gain(new, "consensus_gain", self.consensus_label, gains)

    def _labels(self):
        return {self.consensus_label: "consensus_gain"}

    def bind(self, game, graph):
        bound = super().bind(game, graph)
        if not isinstance(graph, Graph):
            raise GraphError(
                "MultiplierConsensus keeps its agreement integrators on a spanning tree of "
                f"the communication graph, so it needs one fixed ns.Graph, got "
                f"{type(graph).__name__}. On a switching schedule, use "
                "ns.with_constraints(..., copies=False): one multiplier per constraint, shared "
                "by all players, which runs on a schedule"
            )
        tree, _ = spanning_tree(graph.adjacency, range(game.n_players))
        return bound._rebuilt(tree=tree)

    def with_auto(self, auto):
        return self._rebuilt(auto=auto)

    def _rebuilt(self, **changes: Any) -> MultiplierConsensus:
        fields = {"dual_label": self.dual_label, "consensus_label": self.consensus_label,
                  "tree": self.tree, "auto": self.auto, **changes}  # fmt: skip
        return MultiplierConsensus(
            self.inner, self.constraints, self.dual_gain, self.consensus_gain, **fields
        )

    def _edges(self) -> tuple[np.ndarray, np.ndarray]:
        if self.tree is None:
            raise InputError(
                "this MultiplierConsensus is not bound to a graph yet: it is bound when the "
                "loop is built (ns.simulate, ns.closed_loop, ns.analysis.linearize)"
            )
        edges = np.asarray(self.tree, dtype=int).reshape(-1, 2)
        return edges[:, 0], edges[:, 1]

    def _shares(self, x, game) -> jax.Array:
        """``A_i x_i - b_i``, shape ``(N, m)``."""
        A, b = self.constraints.A, self.constraints.b
        owned = jax.ops.segment_sum((A * x[None, :]).T, jnp.asarray(game.owner), game.n_players)
        return owned - b[None, :] / game.n_players

    def multiplier_term(self, lam, game):
        return jnp.sum(self.constraints.A.T * lam[jnp.asarray(game.owner)], axis=1)

    def dual_init(self, x0, game):
        m = self.constraints.n_constraints
        return {
            "lam": jnp.zeros((game.n_players, m), dtype=x0.dtype),
            "sigma": jnp.zeros((self._edges()[0].size, m), dtype=x0.dtype),
        }

    #: each copy λ_i goes to the neighbours; a tree edge's σ_e is read by its parent as it
    #: is at the sample (not through a network part)
    dual_broadcasts: ClassVar[tuple[str, ...]] = ("lam",)

    def dual_owners(self, game):
        # each player's copy λ_i, and each tree edge's σ_e held by its child
        return {"lam": np.arange(game.n_players), "sigma": self._edges()[0]}

    def _b_sigma(self, sigma: jax.Array, n_players: int) -> jax.Array:
        child, parent = self._edges()
        out = jnp.zeros((n_players, sigma.shape[1]), dtype=sigma.dtype)
        return out.at[child].add(sigma).at[parent].add(-sigma)

    def dual_rhs(self, own, x, game, graph):
        lam, sigma = own["lam"], own["sigma"]
        child, parent = self._edges()
        g = (
            self._shares(x, game)
            - self.consensus_gain * (_degree(graph, lam) * lam - graph.neighbour_sum(lam, "lam"))
            - self._b_sigma(sigma, game.n_players)
        )
        return {
            "lam": self.dual_gain * _project(lam, g),
            "sigma": self.dual_gain * (lam[child] - lam[parent]),
        }

    def dual_rest(self, x_star, lam, game):
        # λ_i = λ for all i; B σ = r - 1 mean(r) on the inactive constraints (so that every
        # copy's projected argument is mean(r) < 0) and B σ = r on the active ones (Σ r = 0)
        child, parent = self._edges()
        r = np.asarray(self._shares(jnp.asarray(x_star), game))
        B = np.zeros((game.n_players, child.size))
        B[child, np.arange(child.size)], B[parent, np.arange(child.size)] = 1.0, -1.0
        sigma = np.linalg.pinv(B) @ (r - r.mean(axis=0))
        n = game.n_players
        return {"lam": jnp.tile(jnp.asarray(lam)[None, :], (n, 1)), "sigma": jnp.asarray(sigma)}

    def frozen_own(self, inactive, state):
        lam, sigma = np.shape(state["lam"]), np.shape(state["sigma"])
        return {
            "lam": np.broadcast_to(inactive, lam).copy(),
            "sigma": np.broadcast_to(inactive, sigma).copy(),
        }


def _degree(graph: Any, Z: jax.Array) -> jax.Array:
    """The graph's degrees shaped to scale the rows of ``Z``."""
    return graph.degree.reshape((-1,) + (1,) * (Z.ndim - 1))


def _check_parts(inner: Any, constraints: Any) -> None:
    if not isinstance(inner, AbstractGradientInformation):
        raise InputError(
            "inner must be a gradient-information part (a subclass of "
            f"nashseek.laws.AbstractGradientInformation), got {type(inner).__name__}"
        )
    if isinstance(inner, AbstractMultipliers):
        raise InputError(
            "the law is already constrained: give all shared constraints at once, stacked in "
            "one ns.LinearConstraints(A, b)"
        )
    if not isinstance(constraints, LinearConstraints):
        raise InputError(
            "constraints must be ns.LinearConstraints(A, b) (A x ≤ b over the stacked "
            f"actions), got {type(constraints).__name__}"
        )
    clash = set(inner.state_names) & set(_OWN)
    if clash:
        raise InputError(
            f"the gradient part {type(inner).__name__} has state(s) {sorted(clash)}, the "
            "names of the multipliers' states: rename them to wrap it"
        )


#: What ``dual_gain`` and ``consensus_gain`` read until ``"auto"`` has chosen them.
AUTO_START = 1.0


def _is_auto(value: Any) -> bool:
    return isinstance(value, str) and value == "auto"


def _check_label(name: str, label: Any) -> str:
    if not isinstance(label, str) or not label.isidentifier():
        raise InputError(f"{name} must be a gain name (a Python identifier), got {label!r}")
    return label


def with_constraints(
    law: SeekingLaw,
    constraints: LinearConstraints,
    *,
    dual_gain: Any = "auto",
    consensus_gain: Any = "auto",
    copies: bool | None = None,
) -> SeekingLaw:
    """The law ``law`` seeking the variational GNE of shared constraints ``A x ≤ b``.

    Player ``i`` adds ``A_iᵀ λ`` to its partial gradient; the velocity estimate (the
    observer, the filter) is unchanged, so the law stays velocity-free. The multipliers
    follow projected dual dynamics (see the module docstring for the equations).

    Parameters
    ----------
    law
        Any seeking law (e.g. ``ns.observer_based(...)``, ``ns.distributed_filter_based(...)``).
    constraints
        ``ns.LinearConstraints(A, b)``.
    dual_gain
        ``k_d``: the multipliers' rate (gain ``k_dual``). By default ``"auto"``: chosen when
        the loop is built (:func:`~nashseek.closed_loop`, and so :func:`~nashseek.simulate`
        and the analysis), where the game, the graph and the GNE are known, as the value in
        ``[1e-2, 1e2]`` that minimises the spectral abscissa at the GNE (the fastest local
        rate; :mod:`nashseek.core._auto_gains`). A number is kept as it is (and can be swept
        in a batch); ``simulate`` warns when it makes the loop unstable at the GNE, or more
        than five times slower than the law without constraints.
    consensus_gain
        ``k_c``: the agreement of the players' copies (gain ``k_agree``); used with copies.
        By default ``"auto"``, chosen with ``dual_gain`` in ``[1e-1, 1e2]``.
    copies
        Whether each player keeps its own copy of the multipliers with its share of the
        constraint (:class:`MultiplierConsensus`) or one coordinator holds them
        (:class:`SharedMultipliers`). By default, copies for a distributed law.

    Returns
    -------
    SeekingLaw
        Named ``"constrained_<law>"``; its gains are the law's and ``k_dual`` (and
        ``k_agree``). It rests at :func:`~nashseek.generalized_nash_equilibrium`.

    Examples
    --------
    >>> import nashseek as ns
    >>> game, constraints = ns.games.cournot_capacity()
    >>> law = ns.with_constraints(ns.observer_based(k1=2.0, k2=4.0, k3=4.0), constraints)
    >>> sorted(law.gains())
    ['k1', 'k2', 'k3', 'k_dual']
    """
    if not isinstance(law, SeekingLaw):
        raise InputError(
            "law must be a seeking law such as ns.observer_based(k1=..., k2=..., k3=...), got "
            f"{type(law).__name__}"
        )
    if copies is None:
        copies = law.requires_graph
    if not isinstance(copies, bool):
        raise InputError(f"copies must be True, False or None, got {copies!r}")
    part: AbstractMultipliers
    if copies:
        part = MultiplierConsensus(law.gradient_info, constraints, dual_gain, consensus_gain)
    else:
        part = SharedMultipliers(law.gradient_info, constraints, dual_gain)
    return SeekingLaw(law.k1, part, law.velocity_estimate, name=f"constrained_{law.kind}",
                      input_map=law.input_map)  # fmt: skip
