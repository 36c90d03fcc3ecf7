"""Distributed seeking in N-cluster games: consensus on ``x``, gradient tracking in clusters.

In a :class:`~nashseek.ClusterGame` player ``i`` of cluster ``c`` should descend
``∂F_c/∂x_i = Σ_{j∈c} ∂f_j/∂x_i``, but it knows only its own cost ``f_i`` and
hears only its neighbours. Following Ye, Hu and Lewis (Automatica 2018) and Ye,
Hu, Lewis and Xie (IEEE TAC 2019), it runs two estimators
(:class:`ClusterConsensus`):

1. the leader-following consensus of eq. (dd3) of the paper (Ye, Yin and Yin)
   over the whole graph, for its estimate ``z_i`` of the action profile ``x``;
2. a dynamic average consensus over its cluster's subgraph, with which the
   members track the average of their partials ``φ_j = |c| ∂f_j/∂x_c(z_j)``,
   which is the cluster's gradient ``∂F_c/∂x_c``.

Player ``i`` feeds block ``i`` of its tracked gradient to the velocity-free law
in place of ``∂f_i/∂x_i`` (the observer of eq. d3 or the filter of eqs. eq2-eq3):
:func:`distributed_cluster_observer_based` and :func:`distributed_cluster_filter_based`.
They register no :class:`~nashseek.laws.LawSpec`: the registered laws are those the
paper's example and studies run (on games without clusters), and no theorem of the paper
covers these.
"""

from __future__ import annotations

from typing import Any, ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._validation import check_gain
from ..domain.cluster import ClusterGame
from ..domain.graph import Graph
from ..errors import GraphError, InputError
from ._base import replace_gain
from ._binding import AbstractBindingGradientInformation, Tree, spanning_tree
from ._held import check_row_owners, held_step
from ._law import SeekingLaw
from .filter import HighPassFilter
from .gradient import ConsensusEstimate
from .observer import Observer

__all__ = [
    "ClusterConsensus",
    "distributed_cluster_observer_based",
    "distributed_cluster_filter_based",
    "spanning_trees",
]


def spanning_trees(game: ClusterGame, graph: Graph) -> tuple[Tree, ...]:
    """A spanning tree of each cluster's subgraph, as ``(child, parent)`` edges.

    Breadth-first from the cluster's first member, visiting neighbours in index
    order. Raises :class:`~nashseek.errors.GraphError` naming the first cluster
    whose subgraph (its members and the links among them) is disconnected.
    """
    trees: list[Tree] = []
    for c, members in enumerate(game.clusters):
        edges, reached = spanning_tree(graph.adjacency, members)
        inside = set(members)
        if len(reached) < len(members):
            raise GraphError(
                f"cluster {c} (players {list(members)}) is not connected within itself: "
                f"players {sorted(reached)} hear none of {sorted(inside - reached)} through "
                "links inside the cluster, so its members cannot track the cluster's gradient; "
                "link them or regroup the clusters"
            )
        trees.append(tuple(edges))
    return tuple(trees)


class ClusterConsensus(AbstractBindingGradientInformation):
    """Consensus on ``x`` and gradient tracking within each cluster.

    Player ``i`` in cluster ``c`` keeps its estimate ``z_i`` of ``x`` by the
    leader-following consensus of eq. (dd3) (a :class:`~nashseek.laws.ConsensusEstimate`,
    gain ``k_z``), and evaluates its own cost's partials over its cluster's actions
    there, scaled by the cluster size: ``φ_i = |c| ∂f_i/∂x_c(z_i)``. The members
    track the average of their ``φ_j``, i.e. the cluster's gradient
    ``Σ_{j∈c} ∂f_j/∂x_c``, by a dynamic average consensus on a spanning tree
    ``T_c`` of the cluster's subgraph (Ye, Hu and Lewis, Automatica 2018; Ye, Hu,
    Lewis and Xie, IEEE TAC 2019). Each tree edge ``e = (j, p)`` (child, parent)
    carries an integrator ``ζ_e``, held by the child:

    .. math::

        y_j = φ_j - \\sum_{e = (j, p)} ζ_e + \\sum_{e = (k, j)} ζ_e, \\qquad
        \\dot ζ_e = k_y\\, a_{jp} (y_j - y_p),

    and player ``i`` descends ``[y_i]_i``, block ``i`` of ``y_i``, in place of
    ``∂f_i/∂x_i``. In vector form ``y = φ - B ζ`` and ``ζ' = k_y W Bᵀ y`` with
    ``B`` the tree's incidence matrix, so ``Σ_{j∈c} y_j = Σ_{j∈c} φ_j`` always
    and at rest ``Bᵀ y = 0``: every ``y_j`` equals the average of the ``φ``,
    which is ``∂F_c/∂x_c``. This is the node form of dynamic average consensus,
    ``w' = -k_y L_T y`` with ``y = φ + w`` and ``Σ w = 0``, written with
    ``w = -B ζ``: the node form's sum ``Σ w`` is an invariant that must start at
    zero and adds a zero eigenvalue per cluster coordinate to the linearisation,
    while on the ``|c| - 1`` tree edges ``-k_y W BᵀB`` is Hurwitz, so the rest
    point is isolated and :func:`~nashseek.analysis.spectral_abscissa` is exact.

    The tree is found when the loop is built (:meth:`bind`): each cluster's
    subgraph must be connected. A one-player cluster has no tree and the part
    reduces to eq. (dd3) for that player.

    Parameters
    ----------
    gain
        The consensus gain ``k_z`` of eq. (dd3).
    tracking_gain
        The tracking gain ``k_y``.
    label, tracking_label
        The gains' names in :meth:`~nashseek.laws.SeekingLaw.gains`.
    trees
        The spanning trees, one per cluster, as ``(child, parent)`` edges: set by
        :meth:`bind` when the loop is built; leave it None.
    """

    consensus: ConsensusEstimate
    tracking_gain: jax.Array
    tracking_label: str = eqx.field(static=True, default="k5")
    trees: tuple[Tree, ...] | None = eqx.field(static=True, default=None)

    requires_graph: ClassVar[bool] = True
    anchors_own_estimate: ClassVar[bool] = False
    state_names: ClassVar[tuple[str, ...]] = ("z", "zeta")
    signal_names: ClassVar[tuple[str, ...]] = ("consensus_error",)

    def __init__(
        self,
        gain: Any,
        tracking_gain: Any,
        *,
        label: str = "k4",
        tracking_label: str = "k5",
        trees: tuple[Tree, ...] | None = None,
    ):
        if not isinstance(tracking_label, str) or not tracking_label or tracking_label == label:
            raise InputError(
                f"tracking_label must be a non-empty string other than label ({label!r}), got "
                f"{tracking_label!r}"
            )
        self.consensus = ConsensusEstimate(gain, label=label)
        self.tracking_gain = check_gain(tracking_label, tracking_gain)
        self.tracking_label = tracking_label
        self.trees = trees

    # -- gains -------------------------------------------------------------
    def gains(self):
        return {**self.consensus.gains(), self.tracking_label: self.tracking_gain}

    def with_gains(self, gains):
        new = eqx.tree_at(lambda p: p.consensus, self, self.consensus.with_gains(gains))
        return replace_gain(new, "tracking_gain", self.tracking_label, gains)

    # -- binding and layout -----------------------------------------------
    def bind(self, game, graph):
        if not isinstance(game, ClusterGame):
            raise InputError(
                "ClusterConsensus tracks each cluster's gradient, so game must be a "
                f"ns.ClusterGame(game, clusters), got {type(game).__name__}"
            )
        if not isinstance(graph, Graph):
            raise GraphError(
                "ClusterConsensus keeps its tracking on a spanning tree of each cluster, so it "
                f"needs one fixed ns.Graph, got {type(graph).__name__}; the cluster laws have "
                "no form for a switching schedule: run them on one fixed graph"
            )
        return ClusterConsensus(
            self.consensus.gain,
            self.tracking_gain,
            label=self.consensus.label,
            tracking_label=self.tracking_label,
            trees=spanning_trees(game, graph),
        )

    def _layout(self, game) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(child, parent, column)`` of each entry of ``ζ``: tree edge by tree edge,
        each over its cluster's coordinates."""
        if self.trees is None:
            raise InputError(
                "this ClusterConsensus is not bound to a graph yet: it is bound when the loop "
                "is built (ns.simulate, ns.closed_loop, ns.analysis.linearize)"
            )
        rows = [
            (child, parent, col)
            for c, tree in enumerate(self.trees)
            for child, parent in tree
            for col in game.cluster_coordinates(c)
        ]
        out = np.asarray(rows, dtype=int).reshape(-1, 3)
        return out[:, 0], out[:, 1], out[:, 2]

    def _tracked(self, z: jax.Array, zeta: jax.Array, game) -> jax.Array:
        """``y`` (shape ``(N, n)``): ``φ - B ζ``, row ``j`` zero outside its cluster."""
        child, parent, col = self._layout(game)
        sizes = np.array([len(game.members(c)) for c in game.cluster_index], dtype=float)
        phi = sizes[:, None] * game.cluster_partials(z)
        return phi.at[child, col].add(-zeta).at[parent, col].add(zeta)

    # -- the part ----------------------------------------------------------
    def init(self, x0, game):
        size = self._layout(game)[0].size
        return {**self.consensus.init(x0, game), "zeta": jnp.zeros(size, dtype=x0.dtype)}

    def held_step(self, t, state, x, game, graph, dt):
        # on an affine game the tracked gradients are affine in (z, ζ): the default form's
        # exact step; otherwise its Runge-Kutta substeps
        owners = check_row_owners(
            type(self).__name__, self.row_owners(game), state, game.n_players
        )
        return held_step(
            lambda tau, s: self.rhs(tau, s, x, game, graph),
            t,
            state,
            dt,
            owners=owners,
            affine=bool(game.is_affine()),
            substep=self.sampled_substep,
        )

    def broadcasts(self):
        # z_j goes to the neighbours; a tree edge's ζ_e is read by its parent as it is at
        # the sample (not through a network part)
        return ("z",)

    def row_owners(self, game):
        # z_i per player; each tree edge's integrators ζ_e held by the edge's child
        return {"z": np.arange(game.n_players), "zeta": np.asarray(self._layout(game)[0])}

    def equilibrium(self, x_star, game):
        # z = 1 ⊗ x*; ζ solves B ζ = φ - 1 mean(φ) on each tree (least squares, exact)
        self._layout(game)  # (refuses an unbound part)
        z = self.consensus.equilibrium(x_star, game)["z"]
        sizes = np.array([len(game.members(c)) for c in game.cluster_index], dtype=float)
        phi = sizes[:, None] * game.cluster_partials(z)
        parts = []
        for c, tree in enumerate(self.trees or ()):
            if not tree:
                continue
            members, cols = list(game.members(c)), game.cluster_coordinates(c)
            local = {j: k for k, j in enumerate(members)}
            B = np.zeros((len(members), len(tree)))
            for e, (child, parent) in enumerate(tree):
                B[local[child], e], B[local[parent], e] = 1.0, -1.0
            block = phi[np.ix_(members, cols)]
            pinv = jnp.asarray(np.linalg.pinv(B))
            parts.append((pinv @ (block - jnp.mean(block, axis=0))).reshape(-1))
        zeta = jnp.concatenate(parts) if parts else jnp.zeros(0, dtype=z.dtype)
        return {"z": z, "zeta": zeta}

    def gradient(self, t, state, x, game):
        y = self._tracked(state["z"], state["zeta"], game)
        return y[jnp.asarray(game.owner), jnp.arange(game.n)]  # [y_i]_i

    def reads_measurement_affinely(self, game):
        # the measured x enters only the anchor term of the consensus (dd3)
        return True

    def signals(self, t, state, x):
        return self.consensus.signals(t, state, x)

    def rhs(self, t, state, x, game, graph):
        child, parent, col = self._layout(game)
        y = self._tracked(state["z"], state["zeta"], game)
        weight = graph.adjacency[jnp.asarray(child), jnp.asarray(parent)]
        dzeta = self.tracking_gain * weight * (y[child, col] - y[parent, col])
        return {"z": self.consensus.rhs(t, state, x, game, graph)["z"], "zeta": dzeta}

    def to_errors(self, state, x):
        # z - 1 ⊗ x; ζ is kept (its rest value depends on the costs, not on x alone)
        return {"z": self.consensus.to_errors(state, x)["z"], "zeta": state["zeta"]}

    def from_errors(self, errors, x):
        return {"z": self.consensus.from_errors(errors, x)["z"], "zeta": errors["zeta"]}


def distributed_cluster_observer_based(
    *, k1: Any, k2: Any, k3: Any, k4: Any, k5: Any
) -> SeekingLaw:
    """The distributed observer-based law (dd2)-(dd3) for N-cluster games.

    .. math::

        u_i = -k_1 [y_i]_i - k_1 \\bar v_i

    with ``v̄_i`` from the observer (d3), and ``[y_i]_i`` player ``i``'s block of its
    tracked cluster gradient (:class:`ClusterConsensus`: consensus gain ``k4`` on
    ``z``, tracking gain ``k5``). Run it on a :class:`~nashseek.ClusterGame` with a
    graph in which every cluster's subgraph is connected.
    """
    return SeekingLaw(
        k1,
        ClusterConsensus(k4, k5, label="k4", tracking_label="k5"),
        Observer(k2, k3),
        name="distributed_cluster_observer",
    )


def distributed_cluster_filter_based(*, k1: Any, k2: Any, k3: Any, k4: Any) -> SeekingLaw:
    """The distributed filter-based law (Y1)-(Y3) for N-cluster games.

    .. math::

        u_i = -k_1 [y_i]_i - k_1 y^{\\mathrm{hp}}_i

    with the high-pass filter output of (Y2)-(Y3) (gain ``k2``) in place of the
    velocity and ``[y_i]_i`` from :class:`ClusterConsensus` (consensus gain ``k3``,
    tracking gain ``k4``).
    """
    return SeekingLaw(
        k1,
        ClusterConsensus(k3, k4, label="k3", tracking_label="k4"),
        HighPassFilter(k2),
        name="distributed_cluster_filter",
    )
