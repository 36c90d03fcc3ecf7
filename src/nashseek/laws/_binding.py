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

from ._base import AbstractGradientInformation

__all__ = ["AbstractBindingGradientInformation"]


class AbstractBindingGradientInformation(AbstractGradientInformation):
    """A gradient part that reads static structure from the loop's game and graph:
    implement :meth:`bind`."""

    @abc.abstractmethod
    def bind(self, game: Any, graph: Any) -> AbstractGradientInformation:
        """The part ready to run on ``game`` and ``graph`` (a validated
        :class:`~nashseek.Graph` or :class:`~nashseek.GraphSchedule`), computed
        with NumPy outside ``jit``. Raise :class:`~nashseek.errors.InputError` (or
        :class:`~nashseek.errors.GraphError`) where they do not fit the part."""
