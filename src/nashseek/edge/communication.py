"""The communication options of a run: which network part, which check period, and what
the result records of the broadcasts.

``ns.simulate(..., trigger=, delay=, loss=, quantum=)`` builds an
:class:`~nashseek.Communication` part; ``network=`` takes any
:class:`~nashseek.AbstractNetwork` (a user's own included). Both run in sampled-data
control: the check period is ``sample_period`` if given, else the trigger's ``period``,
else :func:`default_period`.
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import numpy as np

from .._validation import check_real
from ..core.closed_loop import ClosedLoop
from ..core.sampled import stable_period
from ..domain.graph import Graph
from ..errors import InputError, NumericalError
from ..models.network import AbstractNetwork, Communication, PerfectNetwork
from ..models.schedule import GraphSchedule, SwitchingOperator

__all__ = ["network_part", "check_period", "default_period", "communication_fields"]

#: The check period of a trigger on a game whose pseudo-gradient is not affine (where the
#: largest stable sample period is known only locally): 5 ms.
NONLINEAR_PERIOD = 0.005


def network_part(
    law: Any,
    graph: Any,
    *,
    network: Any,
    trigger: Any,
    delay: Any,
    loss: Any,
    quantum: Any,
    key: Any,
) -> AbstractNetwork | None:
    """The network part a run asks for (None: the perfect network)."""
    asked = {
        name: value
        for name, value in (
            ("trigger", trigger),
            ("delay", delay),
            ("loss", loss),
            ("quantum", quantum),
        )  # fmt: skip
        if value is not None
    }
    if network is not None:
        if asked:
            raise InputError(
                f"give either network= or {', '.join(asked)}=, not both: "
                "ns.Communication(trigger, delay=, loss=, quantum=) is what they build"
            )
        if not isinstance(network, AbstractNetwork):
            raise InputError(
                "network must be an instance of a subclass of ns.AbstractNetwork, e.g. "
                f"ns.Communication(ns.EventTrigger()), got {type(network).__name__}"
            )
        part: AbstractNetwork = network
    elif not asked:
        return None
    else:  # (Communication checks each value and names it)
        part = Communication(
            trigger, delay=0 if delay is None else delay, loss=0.0 if loss is None else loss,
            quantum=quantum, key=key,
        )  # fmt: skip
    if not part.communicates:
        return part
    names = ", ".join(asked) or "network"
    if not law.requires_graph:
        raise InputError(
            f"{names}: the {law.kind} law is centralized (every player knows every action), "
            "so there are no broadcasts to trigger, delay, lose or round; use a distributed "
            "law (distributed_observer, distributed_filter)"
        )
    if not isinstance(graph, Graph | GraphSchedule):
        raise InputError(
            f"{names}: communication runs on an ns.Graph or an ns.GraphSchedule, got "
            f"{type(graph).__name__}"
        )
    return part


def default_period(loop: ClosedLoop) -> tuple[float, str]:
    """The default check period of a trigger and how it was chosen.

    Half of the largest stable sample period of periodic sampling
    (:func:`~nashseek.analysis.max_sample_period`) for a game with an affine
    pseudo-gradient on a fixed graph, and :data:`NONLINEAR_PERIOD` otherwise (a game
    that is not affine, where the bound is only local, or a switching graph, where no
    period map is fixed).
    """
    game = loop.game
    if not game.is_affine():
        return NONLINEAR_PERIOD, f"{NONLINEAR_PERIOD:g} s (the game is not affine)"
    if isinstance(loop.graph, SwitchingOperator):
        return NONLINEAR_PERIOD, f"{NONLINEAR_PERIOD:g} s (the graph switches)"
    plain = eqx.tree_at(lambda lp: lp.network, loop, PerfectNetwork())  # periodic sampling
    rest = plain.rest_state()  # (the loop's rest point: the GNE of a constrained law)
    _, rho, bound = stable_period(plain, rest, rtol=1e-3)
    if rho[0] >= 1 or bound == 0.0:
        raise NumericalError(
            "trigger: no stable sample period was found for these gains (the continuous "
            "closed loop is not stable); check the gains or give sample_period="
        )
    longest = 10.0 if bound is None else bound
    return 0.5 * longest, f"{0.5 * longest:.6g} s, half of max_sample_period ({longest:.6g} s)"


def check_period(loop: ClosedLoop, sample_period: Any) -> tuple[float | None, str | None]:
    """The sample period of a run with a network part: ``sample_period``, the trigger's
    period or the default (and where it came from)."""
    part = loop.network
    if not part.communicates:
        return sample_period, None
    trigger = getattr(part, "trigger", None)
    own = None if trigger is None else trigger.period
    if sample_period is not None:
        period = check_real("sample_period", sample_period, positive=True)
        if own is not None and abs(own - period) > 1e-12 * period:
            raise InputError(
                f"sample_period = {period:g} and trigger.period = {own:g} differ: the trigger "
                "is checked at the samples, so give one of them"
            )
        return period, "sample_period"
    if own is not None:
        return own, "trigger.period"
    return default_period(loop)


def communication_fields(
    loop: ClosedLoop, sol: Any, graph: Any, t0: float, period: float | None, n_samples: int
) -> dict[str, Any]:
    """``broadcasts``, ``broadcast_times`` and the message statistics of a sampled run of
    a distributed law (empty for a continuous or centralized run)."""
    if period is None or graph is None or not loop.law.requires_graph:
        return {}
    samples = t0 + period * np.arange(n_samples)
    hearers = _hearers(graph, samples)  # (samples, N): the neighbours who hear each player
    if sol.records is None:  # periodic: every player at every sample
        n = graph.n_players
        book = np.ones((n_samples, n), dtype=bool)
        counts = np.full(n, n_samples, dtype=np.int64)
        delivered = int(hearers.sum())
    else:
        book = np.asarray(sol.records)[:n_samples].astype(bool)
        totals = loop.network.counts(sol.final_state.network)
        counts = np.asarray(totals["broadcasts"], dtype=np.int64)
        delivered = int(totals["delivered"])
    times = [samples[book[:, i]] for i in range(book.shape[1])]
    return {
        "broadcasts": counts,
        "broadcast_times": times,
        "stats": {
            "broadcasts": int(counts.sum()),
            "messages": int((book * hearers).sum()),
            "delivered": delivered,
            "check_period": period,
        },
    }


def _hearers(graph: Graph | GraphSchedule, samples: np.ndarray) -> np.ndarray:
    """``(samples, N)``: how many neighbours hear player ``j`` at each sample (the graph in
    force there: a schedule's switch at a sample time already holds at it)."""
    if isinstance(graph, Graph):
        degree = np.count_nonzero(graph.adjacency, axis=0)
        return np.broadcast_to(degree, (samples.size, degree.size))
    if samples.size == 0:
        return np.zeros((0, graph.n_players), dtype=np.int64)
    times, modes = graph.switches(max(float(samples[-1]), 0.0) + 1.0)  # (past the last)
    degrees = np.stack([np.count_nonzero(g.adjacency, axis=0) for g in graph.graphs])
    return degrees[np.asarray(modes)[np.searchsorted(times, samples, side="right")]]


def check_delay(part: AbstractNetwork | None, sample_period: float | None, t0: float,
                t1: float) -> None:  # fmt: skip
    """Refuse a delay of at least the run's number of periods (no message would arrive
    within it), before the delayed messages' buffer is allocated."""
    delay = getattr(part, "delay", 0) if isinstance(part, Communication) else 0
    if not delay or sample_period is None:
        return
    periods = int(np.ceil((t1 - t0) / sample_period - 1e-9))
    if delay >= periods:
        raise InputError(
            f"delay: {delay} periods is at least the run's {periods} periods of "
            f"{sample_period:g} s from t0 = {t0:g} to t1 = {t1:g}: no message would arrive "
            "before the end; give a delay below the number of periods "
            "(ns.analysis.max_delay gives the largest stable one)"
        )
