"""The result of a simulation or a batch: NumPy arrays, summaries, exports.

One :class:`SimulationResult` type serves :func:`~nashseek.simulate` (one run) and
:func:`~nashseek.simulate_batch` (every array with a leading member axis ``B``; ``result[b]``
is member ``b`` as a single result). Every state and signal of the law's parts is read by
its name, ``result.states["xbar"]`` or ``result.xbar``, whatever part declares it.

Figures of a result are drawn by :mod:`nashseek.plotting`
(``plot_positions(result)``, ...): data classes do not import the view layer.
"""

from __future__ import annotations

import csv
import os
import warnings
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from jaxtyping import Float, Int

from ..core.solution import Outcome
from ..domain.game import AbstractGame
from ..domain.graph import Graph
from ..errors import InputError
from ..laws._law import SeekingLaw
from ..models.schedule import GraphSchedule

__all__ = ["SimulationResult", "BatchResult"]

#: The communication statistics that a batch holds per member (shape ``(B,)``).
MEMBER_STATS = ("broadcasts", "messages", "delivered")


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """Trajectories of one closed-loop simulation, or of a batch of them.

    A batch (:func:`~nashseek.simulate_batch`) has a leading member axis ``B`` on every
    array but ``t``; ``len(result)`` is ``B`` and ``result[b]`` member ``b``.

    Attributes
    ----------
    t : ndarray, shape (T,)
        Recorded times.
    x, v : ndarray, shape ([B,] T, n), or None
        Actions and velocities (None where only the final state was kept,
        ``save=ns.Save(trajectories=False)``).
    u : ndarray, shape ([B,] T, n), or None
        The commanded control inputs.
    u_applied : ndarray, shape ([B,] T, n), or None
        The inputs the plant received (after the actuator model; equal to
        ``u`` with the ideal actuator).
    w_hat : ndarray, shape ([B,] T, n), or None
        The velocity estimate the law fed back (``v̄``, ``y`` or ``v``).
    estimates : dict of ndarray
        Every estimator state and part signal that was kept, by name: ``xbar``,
        ``vbar`` (observer), ``xhat``, ``y`` (filter), ``z`` (consensus, shape
        ``([B,] T, N, n)``), or the names a part of your own declares.
    law, game, graph
        What was simulated.
    stats : dict
        Solver name, tolerances, step counts and wall time.
    final_x, final_v : ndarray, shape ([B,] n)
        The state at ``t1`` (NaN for a failed member).
    outcome : int or ndarray of int, shape ([B],)
        :class:`~nashseek.Outcome` code (``SUCCESS`` for a single result, which raises
        on failure instead).
    t_final : float or ndarray, shape ([B],)
        The time reached.
    num_steps : int or ndarray of int, shape ([B],)
        Solver steps.
    x0 : ndarray, shape ([B,] n)
        Initial actions.
    gains : dict of float or ndarray of shape (B,)
        Every gain of the law (per member for a batch).
    broadcasts : ndarray of int, shape ([B,] N), or None
        Sampled runs of a distributed law: how many times each player broadcast
        (every sample when periodic; what the trigger decided otherwise).
        ``stats["messages"]`` counts the point-to-point messages (a broadcast times
        the neighbours who hear it), ``stats["delivered"]`` those that arrived (per
        member for a batch).
    broadcast_times : list of ndarray, or None
        Per player, the times of its broadcasts (for a batch: one such list per member).
    """

    t: Float[np.ndarray, " T"]
    x: Float[np.ndarray, "*B T n"] | None
    v: Float[np.ndarray, "*B T n"] | None
    u: Float[np.ndarray, "*B T n"] | None
    u_applied: Float[np.ndarray, "*B T n"] | None
    w_hat: Float[np.ndarray, "*B T n"] | None
    estimates: dict[str, Float[np.ndarray, "*B T ..."]]
    law: SeekingLaw
    game: AbstractGame
    graph: Graph | GraphSchedule | None = None
    stats: dict[str, Any] = field(default_factory=dict)
    final_x: Float[np.ndarray, "*B n"] | None = None
    final_v: Float[np.ndarray, "*B n"] | None = None
    outcome: Int[np.ndarray, "*B"] | int = int(Outcome.SUCCESS)
    t_final: Float[np.ndarray, "*B"] | float | None = None
    num_steps: Int[np.ndarray, "*B"] | int | None = None
    x0: Float[np.ndarray, "*B n"] | None = None
    gains: dict[str, Any] = field(default_factory=dict)
    #: sampled runs of a distributed law: how many times each player broadcast
    broadcasts: Int[np.ndarray, "*B N"] | None = None
    #: sampled runs of a distributed law: per player, the times of its broadcasts
    broadcast_times: list[Any] | None = None

    def __post_init__(self) -> None:
        # a single result built from its trajectory: the summaries follow from it
        fill: dict[str, Any] = {}
        if self.final_x is None and self.x is not None:
            fill["final_x"] = self.x[..., -1, :]
        if self.final_v is None and self.v is not None:
            fill["final_v"] = self.v[..., -1, :]
        if self.x0 is None and self.x is not None:
            fill["x0"] = self.x[..., 0, :]
        if self.t_final is None:
            fill["t_final"] = float(self.t[-1])
        if self.num_steps is None:
            fill["num_steps"] = self.stats.get("num_steps", 0)
        if not self.gains:
            fill["gains"] = dict(self.law.gains())
        for name, value in fill.items():
            object.__setattr__(self, name, value)

    # -- batches -----------------------------------------------------------------
    @property
    def is_batch(self) -> bool:
        """Whether this holds a batch (a leading member axis)."""
        return np.ndim(self.outcome) > 0

    def __len__(self) -> int:
        if not self.is_batch:
            raise TypeError("a single SimulationResult has no length; a batch has B members")
        return int(np.shape(self.outcome)[0])

    def __bool__(self) -> bool:
        return True

    def __getitem__(self, b: int) -> SimulationResult:
        """Member ``b`` of a batch, as a single result."""
        if not self.is_batch:
            raise TypeError("a single SimulationResult has no members; index a batch")
        size = len(self)
        if not isinstance(b, int | np.integer) or not -size <= b < size:
            raise IndexError(f"member index must be an integer in [-{size}, {size}), got {b!r}")
        take = lambda a: None if a is None else a[b]  # noqa: E731
        arrays = ("x", "v", "u", "u_applied", "w_hat", "final_x", "final_v", "x0")
        return replace(
            self,
            **{name: take(getattr(self, name)) for name in arrays},  # type: ignore[arg-type]
            estimates={k: a[b] for k, a in self.estimates.items()},
            outcome=int(self.outcome[b]),  # type: ignore[index]
            t_final=float(self.t_final[b]),  # type: ignore[index]
            num_steps=int(self.num_steps[b]),  # type: ignore[index]
            gains={k: float(np.broadcast_to(g, (size,))[b]) for k, g in self.gains.items()},
            stats={**self.stats, **self._member_stats(b), "member": int(b)},
            broadcasts=take(self.broadcasts),
            broadcast_times=None if self.broadcast_times is None else self.broadcast_times[b],
        )

    def _member_stats(self, b: int) -> dict[str, Any]:
        """The communication counts that a batch holds per member, of member ``b``."""
        if self.broadcasts is None:
            return {}
        return {k: int(self.stats[k][b]) for k in MEMBER_STATS}

    @property
    def ok(self) -> Any:
        """Whether the run (each member) reached ``t1``."""
        return np.asarray(self.outcome) == Outcome.SUCCESS

    @property
    def failed(self) -> np.ndarray:
        """Indices of the members that did not reach ``t1``."""
        return np.flatnonzero(~np.atleast_1d(self.ok))

    def failures(self) -> dict[int, str]:
        """``{index: what happened}`` for every failed member."""
        outcome = np.atleast_1d(self.outcome)
        t_final = np.atleast_1d(np.asarray(self.t_final))
        reasons = self.stats.get("failure_reasons", {})
        out = {}
        for b in map(int, self.failed):
            text = f"{Outcome(int(outcome[b])).name.lower()} at t = {t_final[b]:.6g}"
            out[b] = f"{text}: {reasons[b]}" if b in reasons else text
        return out

    @property
    def x0s(self) -> np.ndarray:
        """The members' initial actions (the name :class:`BatchResult` had)."""
        assert self.x0 is not None
        return self.x0

    @property
    def plants(self) -> tuple[str, ...]:
        """The players' plants by name (``"double"``, ``"single"``, a plant's own
        ``kind``): ``stats["plants"]`` where they were given, else double integrators."""
        names = self.stats.get("plants")
        if names is not None:
            return tuple(names)
        return ("double",) * self.game.n_players

    @property
    def strategy(self) -> SeekingLaw:
        """Deprecated: the law (``result.law``)."""
        warnings.warn(
            "SimulationResult.strategy is deprecated: use result.law",
            DeprecationWarning,
            stacklevel=2,
        )
        return self.law

    # -- the parts' states and signals, by name ------------------------------------
    @property
    def states(self) -> dict[str, np.ndarray]:
        """The estimator states that were kept, by the names their parts declare."""
        return {k: self.estimates[k] for k in self.law.state_names if k in self.estimates}

    def __getattr__(self, name: str) -> Any:
        # a part's state or signal by its name: result.xbar, result.z, result.eta1, ...
        if name.startswith("__") or "estimates" not in self.__dict__:
            raise AttributeError(name)
        estimates = self.__dict__["estimates"]
        if name in estimates:
            return estimates[name]
        law = self.__dict__["law"]
        if name in law.state_names:
            raise AttributeError(
                f"the estimator state {name!r} was not saved (save="
                f"{self.__dict__['stats'].get('save', 'signals')!r}); simulate with "
                "save='all' to keep it"
            )
        have = sorted(estimates) or ["none"]
        raise AttributeError(
            f"the {law.name} law has no estimator state {name!r} (nor a signal, nor is it an "
            f"attribute of {type(self).__name__}); it has {', '.join(have)}"
        )

    # -- summaries ---------------------------------------------------------------
    def distance_to(self, x_star: Any) -> Float[np.ndarray, "*B T"]:
        """``‖x(t) - x*‖`` (Euclidean) at every recorded time, shape ``([B,] T)``."""
        x_star = self.game.check_action("x_star", x_star)
        return np.linalg.norm(self._trajectory("distance_to") - x_star, axis=-1)

    def final_distance_to(self, x_star: Any) -> Float[np.ndarray, "*B"]:
        """``‖x(t1) - x*‖``, shape ``([B],)``."""
        x_star = self.game.check_action("x_star", x_star)
        return np.linalg.norm(np.asarray(self.final_x) - x_star, axis=-1)

    def velocity_norm(self) -> Float[np.ndarray, "*B T"]:
        """``‖v(t)‖`` at every recorded time."""
        return np.linalg.norm(self.trajectory("v", what="velocity_norm"), axis=-1)

    def consensus_error(self) -> Float[np.ndarray, " T"]:
        """``‖z(t) - 1 ⊗ x(t)‖`` at every recorded time (distributed laws only).

        Needs the estimates (``save="all"``); ``estimates["consensus_error"]``
        holds ``max_i ‖z_i - x‖`` either way.
        """
        z = self.z
        x = self._trajectory("consensus_error")
        return np.linalg.norm((z - x[..., None, :]).reshape(*x.shape[:-1], -1), axis=-1)

    def trajectory(self, name: str = "x", *, what: str | None = None) -> np.ndarray:
        """The recorded trajectory ``name`` (``"x"``, ``"v"``, ``"u"``, ...): ``([B,] T, n)``.

        Raises :class:`~nashseek.InputError` naming ``what`` needs it when the run did not
        save it.
        """
        data = getattr(self, name, None)
        if data is None:
            raise InputError(
                f"{what or name} needs trajectories: run with save='trajectories' (or ns.Save())"
            )
        return data

    def _trajectory(self, what: str) -> np.ndarray:
        return self.trajectory("x", what=what)

    # -- exports -----------------------------------------------------------------
    def _single(self, what: str) -> None:
        if self.is_batch:
            raise InputError(f"{what} exports one run: take a member first, result[b].{what}")
        self._trajectory(what)

    def columns(self, *, estimates: bool = False) -> dict[str, np.ndarray]:
        """Flat columns ``t, x1..xn, v1..vn`` (and, if asked, estimator states).

        Estimator columns are named like ``xbar3`` or ``z2_5`` (player 2's
        estimate of coordinate 5), 1-based to match ``x1..xn``.
        """
        self._single("columns")
        out: dict[str, np.ndarray] = {"t": self.t}
        for name, arr in (("x", self.x), ("v", self.v)):
            assert arr is not None
            for c in range(arr.shape[1]):
                out[f"{name}{c + 1}"] = arr[:, c]
        if estimates:
            for name, arr in sorted(self.estimates.items()):
                if arr.ndim == 1:  # a scalar signal, e.g. the consensus error
                    out[name] = arr
                elif arr.ndim == 2:
                    for c in range(arr.shape[1]):
                        out[f"{name}{c + 1}"] = arr[:, c]
                else:
                    for i in range(arr.shape[1]):
                        for c in range(arr.shape[2]):
                            out[f"{name}{i + 1}_{c + 1}"] = arr[:, i, c]
        return out

    def to_dict(self) -> dict[str, Any]:
        """A dict of arrays with named dimensions, ready for ``xarray.Dataset``.

        ``xarray.Dataset({k: (dims, a) for k, (dims, a) in d["data_vars"].items()},
        coords=d["coords"])`` rebuilds it.
        """
        self._single("to_dict")
        data: dict[str, tuple[tuple[str, ...], Any]] = {
            name: (("t", "coordinate"), getattr(self, name))
            for name in ("x", "v", "u", "u_applied", "w_hat")
            if getattr(self, name) is not None  # (save="plant" keeps x and v alone)
        }
        for name, arr in self.estimates.items():
            dims = {1: ("t",), 2: ("t", "coordinate")}.get(arr.ndim, ("t", "player", "coordinate"))
            data[name] = (dims, arr)
        return {
            "coords": {
                "t": self.t,
                "coordinate": np.arange(self.game.n),
                "player": np.arange(self.game.n_players),
                "owner": ("coordinate", np.asarray(self.game.owner)),
            },
            "data_vars": data,
            "attrs": {"law": self.law.name, **self.law.gains()},
        }

    def to_dataframe(self, *, estimates: bool = False):
        """A wide :class:`pandas.DataFrame` indexed by ``t`` (needs pandas)."""
        try:
            import pandas as pd
        except ImportError:  # pragma: no cover - depends on the environment
            raise ImportError("to_dataframe needs pandas: pip install pandas") from None
        cols = self.columns(estimates=estimates)
        t = cols.pop("t")
        return pd.DataFrame(cols, index=pd.Index(t, name="t"))

    def to_xarray(self):
        """An :class:`xarray.Dataset` (needs xarray)."""
        try:
            import xarray as xr
        except ImportError:  # pragma: no cover - depends on the environment
            raise ImportError("to_xarray needs xarray: pip install xarray") from None
        d = self.to_dict()
        return xr.Dataset(d["data_vars"], coords=d["coords"], attrs=d["attrs"])

    def to_csv(self, path: str | os.PathLike, *, estimates: bool = False) -> None:
        """Write columns ``t, x1..xn, v1..vn`` (plus estimates, if asked) to CSV."""
        cols = self.columns(estimates=estimates)
        names = list(cols)
        table = np.column_stack([cols[k] for k in names])
        try:
            with open(path, "w", newline="") as fh:
                writer = csv.writer(fh)
                writer.writerow(names)
                writer.writerows(table.tolist())
        except OSError as err:
            raise InputError(f"cannot write CSV to path {os.fspath(path)!r}: {err}") from err

    def __repr__(self) -> str:
        head = f"SimulationResult({self.law!r}, t=[{self.t[0]:g}, {self.t[-1]:g}], T={len(self.t)}"
        if self.is_batch:
            return f"{head}, B={len(self)}, failed={len(self.failed)})"
        return f"{head}, n={self.game.n})"


#: Deprecated: :func:`~nashseek.simulate_batch` returns a :class:`SimulationResult` with a
#: member axis; the name is kept for one release.
BatchResult = SimulationResult
