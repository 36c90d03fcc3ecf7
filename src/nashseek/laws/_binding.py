"""The ability of a gradient part to bind to the concrete game and graph of a loop.

Some parts need static structure that only the concrete game and communication
graph give: which edges a cluster's tracking runs on
(:class:`~nashseek.laws.ClusterConsensus` keeps integrators on a spanning tree
of each cluster's subgraph), or a check that the graph suits them. Such a part
subclasses :class:`AbstractBindingGradientInformation`; :func:`~nashseek.closed_loop`
calls its :meth:`~AbstractBindingGradientInformation.bind` once, after the graph
is validated, and runs the part that it returns.
"""

from __future__ import annotations

import abc
from typing import Any

import numpy as np

from ._base import AbstractGradientInformation

__all__ = ["AbstractBindingGradientInformation", "spanning_tree"]

Tree = tuple[tuple[int, int], ...]


def spanning_tree(adjacency: Any, members: Any) -> tuple[Tree, set[int]]:
    """A spanning tree of the subgraph of ``members`` (its links among themselves), as
    ``(child, parent)`` edges, and the members it reaches.

    Breadth-first from the first member, visiting neighbours in index order; the tree
    spans the subgraph where every member is reached.
    """
    A = np.asarray(adjacency)
    members = [int(m) for m in members]
    inside = set(members)
    reached, frontier = {members[0]}, [members[0]]
    edges: list[tuple[int, int]] = []
    while frontier:
        parent = frontier.pop(0)
        for child in (int(k) for k in np.flatnonzero(A[parent])):
            if child in inside and child not in reached:
                reached.add(child)
                edges.append((child, parent))
                frontier.append(child)
    return tuple(edges), reached


class AbstractBindingGradientInformation(AbstractGradientInformation):
    """A gradient part that reads static structure from the loop's game and graph:
    implement :meth:`bind`."""

    @abc.abstractmethod
    def bind(self, game: Any, graph: Any) -> AbstractGradientInformation:
        """The part ready to run on ``game`` and ``graph`` (a validated
        :class:`~nashseek.Graph` or :class:`~nashseek.GraphSchedule`), computed
        with NumPy outside ``jit``. Raise :class:`~nashseek.errors.InputError` (or
        :class:`~nashseek.errors.GraphError`) where they do not fit the part."""
