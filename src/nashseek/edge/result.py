"""The result of a simulation: trajectories as NumPy arrays, summaries, exports.

Figures of a result are drawn by :mod:`nashseek.plotting`
(``plot_positions(result)``, ...): data classes do not import the view layer.
"""

from __future__ import annotations

import csv
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from jaxtyping import Float

from ..domain.game import AbstractGame
from ..domain.graph import Graph
from ..errors import InputError
from ..laws._base import SeekingLaw
from ..models.schedule import GraphSchedule

__all__ = ["SimulationResult"]


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """Trajectories of one closed-loop simulation.

    Attributes
    ----------
    t : ndarray, shape (T,)
        Recorded times.
    x, v : ndarray, shape (T, n)
        Actions and velocities.
    u : ndarray, shape (T, n)
        The commanded control inputs.
    u_applied : ndarray, shape (T, n)
        The inputs the plant received (after the actuator model; equal to
        ``u`` with the ideal actuator).
    w_hat : ndarray, shape (T, n)
        The velocity estimate the law fed back (``v̄``, ``y`` or ``v``).
    estimates : dict of ndarray
        Every estimator state and signal by name: ``xbar``, ``vbar`` (observer),
        ``xhat``, ``y`` (filter), ``z`` (consensus, shape ``(T, N, n)``).
    strategy, game, graph
        What was simulated.
    stats : dict
        Solver name, tolerances, step counts and wall time.
    """

    t: Float[np.ndarray, " T"]
    x: Float[np.ndarray, "T n"]
    v: Float[np.ndarray, "T n"]
    u: Float[np.ndarray, "T n"]
    u_applied: Float[np.ndarray, "T n"]
    w_hat: Float[np.ndarray, "T n"]
    estimates: dict[str, Float[np.ndarray, "T ..."]]
    strategy: SeekingLaw
    game: AbstractGame
    graph: Graph | GraphSchedule | None = None
    stats: dict[str, Any] = field(default_factory=dict)

    # -- estimator states ------------------------------------------------
    def _estimate(self, name: str) -> np.ndarray:
        try:
            return self.estimates[name]
        except KeyError:
            if name in self.strategy.state_names:
                raise AttributeError(
                    f"the estimator state {name!r} was not saved (save="
                    f"{self.stats.get('save', 'signals')!r}); simulate with save='all' to keep it"
                ) from None
            have = sorted(self.estimates) or ["none"]
            raise AttributeError(
                f"the {self.strategy.kind} law has no estimator state {name!r}; "
                f"it has {', '.join(have)}"
            ) from None

    @property
    def xbar(self) -> Float[np.ndarray, "T n"]:
        """Observer position estimate ``x̄`` (eq. d3), shape ``(T, n)``."""
        return self._estimate("xbar")

    @property
    def vbar(self) -> Float[np.ndarray, "T n"]:
        """Observer velocity estimate ``v̄`` (eq. d3), shape ``(T, n)``."""
        return self._estimate("vbar")

    @property
    def xhat(self) -> Float[np.ndarray, "T n"]:
        """Filter state ``x̂`` (eq. eq3), shape ``(T, n)``."""
        return self._estimate("xhat")

    @property
    def y(self) -> Float[np.ndarray, "T n"]:
        """Filter output ``y = -x̂ + k2 x`` (eq. eq2), shape ``(T, n)``."""
        return self._estimate("y")

    @property
    def z(self) -> Float[np.ndarray, "T N n"]:
        """Consensus estimates ``z`` (eq. dd3), shape ``(T, N, n)``: ``z[t, i]`` is
        player ``i``'s estimate of the whole action profile."""
        return self._estimate("z")

    # -- summaries -------------------------------------------------------
    @property
    def final_x(self) -> Float[np.ndarray, " n"]:
        return self.x[-1]

    @property
    def final_v(self) -> Float[np.ndarray, " n"]:
        return self.v[-1]

    def distance_to(self, x_star: Any) -> Float[np.ndarray, " T"]:
        """``‖x(t) - x*‖`` (Euclidean) at every recorded time, shape ``(T,)``."""
        x_star = self.game.check_action("x_star", x_star)
        return np.linalg.norm(self.x - x_star, axis=1)

    def velocity_norm(self) -> Float[np.ndarray, " T"]:
        """``‖v(t)‖`` at every recorded time."""
        return np.linalg.norm(self.v, axis=1)

    def consensus_error(self) -> Float[np.ndarray, " T"]:
        """``‖z(t) - 1 ⊗ x(t)‖`` at every recorded time (distributed laws only).

        Needs the estimates (``save="all"``); ``estimates["consensus_error"]``
        holds ``max_i ‖z_i - x‖`` either way.
        """
        z = self.z
        return np.linalg.norm((z - self.x[:, None, :]).reshape(len(self.t), -1), axis=1)

    # -- exports ---------------------------------------------------------
    def columns(self, *, estimates: bool = False) -> dict[str, np.ndarray]:
        """Flat columns ``t, x1..xn, v1..vn`` (and, if asked, estimator states).

        Estimator columns are named like ``xbar3`` or ``z2_5`` (player 2's
        estimate of coordinate 5), 1-based to match ``x1..xn``.
        """
        out: dict[str, np.ndarray] = {"t": self.t}
        for name, arr in (("x", self.x), ("v", self.v)):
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
        data: dict[str, tuple[tuple[str, ...], np.ndarray]] = {
            "x": (("t", "coordinate"), self.x),
            "v": (("t", "coordinate"), self.v),
            "u": (("t", "coordinate"), self.u),
            "u_applied": (("t", "coordinate"), self.u_applied),
            "w_hat": (("t", "coordinate"), self.w_hat),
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
            "attrs": {"law": self.strategy.kind, **self.strategy.gains()},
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
        return (
            f"SimulationResult({self.strategy!r}, t=[{self.t[0]:g}, {self.t[-1]:g}], "
            f"T={len(self.t)}, n={self.x.shape[1]})"
        )
