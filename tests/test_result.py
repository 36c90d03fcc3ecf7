"""SimulationResult: arrays, summaries, plots and exports."""

from __future__ import annotations

import csv
import dataclasses

import numpy as np
import pytest
from matplotlib.figure import Figure

import _cases
import _reference as ref
import nashseek as ns
from _cases import N_POINTS, T1
from nashseek.plotting import (
    LAW_TITLES,
    plot_distance,
    plot_positions,
    plot_velocities,
)


@pytest.fixture(scope="module")
def obs_res():
    return _cases.run("paper", "observer")


@pytest.fixture(scope="module")
def dist_res():
    return _cases.run("paper", "distributed_filter", "ring")


def test_ts_are_returned_exactly(paper_game):
    ts = T1 * np.linspace(0.0, 1.0, N_POINTS) ** 2  # uneven, same length: no recompile
    res = ns.simulate(paper_game, _cases.make_law("observer"), ref.PAPER_X0, T1, ts=ts)
    np.testing.assert_array_equal(res.t, ts)
    np.testing.assert_array_equal(res.x[0], ref.PAPER_X0)
    # the same trajectory as on the uniform grid where the two grids meet (t = 0, 2.5, 10)
    base = _cases.run("paper", "observer")
    for k_uneven, k_uniform in ((0, 0), (100, 50), (200, 200)):
        assert ts[k_uneven] == pytest.approx(base.t[k_uniform], abs=1e-12)
        np.testing.assert_allclose(res.x[k_uneven], base.x[k_uniform], atol=1e-7)


@pytest.mark.slow
def test_shapes(obs_res, dist_res):
    T = N_POINTS
    assert obs_res.t.shape == (T,)
    for arr in (obs_res.x, obs_res.v, obs_res.u, obs_res.w_hat, obs_res.xbar, obs_res.vbar):
        assert arr.shape == (T, 10)
        assert isinstance(arr, np.ndarray)
    assert dist_res.z.shape == (T, 5, 10)
    assert dist_res.xhat.shape == dist_res.y.shape == (T, 10)
    q = _cases.run("quad132", "observer")
    assert q.x.shape == (T, 6) and q.v.shape == (T, 6)
    assert "T=201" in repr(obs_res) and "n=10" in repr(obs_res)


def test_u_is_the_control_law(obs_res):
    # u = -k1 (P(x) + v̄) (d2), with P written by hand
    P = np.stack([ref.paper_P(x) for x in obs_res.x])
    np.testing.assert_allclose(obs_res.u, -4.0 * (P + obs_res.vbar), rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(obs_res.w_hat, obs_res.vbar)


def test_summaries(obs_res, paper_x_star):
    d = obs_res.distance_to(paper_x_star)
    assert d.shape == (N_POINTS,)
    np.testing.assert_allclose(d, np.sqrt(((obs_res.x - paper_x_star) ** 2).sum(axis=1)))
    np.testing.assert_allclose(obs_res.velocity_norm(), np.sqrt((obs_res.v**2).sum(axis=1)))
    np.testing.assert_array_equal(obs_res.final_x, obs_res.x[-1])
    np.testing.assert_array_equal(obs_res.final_v, obs_res.v[-1])


def test_result_is_immutable(obs_res):
    with pytest.raises(dataclasses.FrozenInstanceError):
        obs_res.t = None


@pytest.mark.parametrize(
    "game_name,kind,missing,available",
    [
        ("paper", "observer", "z", ["vbar", "xbar"]),
        ("paper", "observer", "y", ["vbar", "xbar"]),
        ("paper", "filter", "xbar", ["xhat", "y"]),
        ("paper", "velocity_feedback", "vbar", ["none"]),
    ],
)
def test_missing_estimator_is_an_attribute_error(game_name, kind, missing, available):
    res = _cases.run(game_name, kind)
    with pytest.raises(
        AttributeError,
        match=rf"the {kind} law has no estimator state "
        rf"'{missing}'",
    ) as info:
        getattr(res, missing)
    for name in available:
        assert name in str(info.value)
    assert not hasattr(res, missing)


def test_consensus_error_needs_a_distributed_law(obs_res):
    with pytest.raises(AttributeError, match="'z'"):
        obs_res.consensus_error()


# -- plots -----------------------------------------------------------------
def test_plot_positions(obs_res, paper_x_star):
    fig, ax = plot_positions(obs_res)
    assert isinstance(fig, Figure) and ax.figure is fig
    assert len(ax.lines) == 10  # one per coordinate x_ik
    np.testing.assert_array_equal(ax.lines[3].get_ydata(), obs_res.x[:, 3])
    np.testing.assert_array_equal(ax.lines[3].get_xdata(), obs_res.t)
    assert ax.lines[3].get_label() == "$x_{22}$"
    assert ax.get_title() == LAW_TITLES["observer"]
    # with the equilibrium: one extra horizontal reference line per coordinate
    fig, ax = plot_positions(obs_res, x_star=paper_x_star, title="custom")
    assert len(ax.lines) == 20
    assert ax.get_title() == "custom"
    refs = [ln for ln in ax.lines if ln.get_ydata()[0] == ln.get_ydata()[-1]]
    assert sorted(r.get_ydata()[0] for r in refs) == pytest.approx(sorted(paper_x_star))


def test_plot_velocities_and_given_axes(obs_res):
    base_fig = Figure()
    axes = base_fig.subplots(1, 2)
    fig, ax = plot_velocities(obs_res, ax=axes[1])
    assert fig is base_fig and ax is axes[1]
    assert len(ax.lines) == 10
    np.testing.assert_array_equal(ax.lines[0].get_ydata(), obs_res.v[:, 0])
    assert len(axes[0].lines) == 0


def test_plot_unequal_dims():
    res = _cases.run("quad132", "observer")
    fig, ax = plot_positions(res)
    assert len(ax.lines) == 6
    labels = [ln.get_label() for ln in ax.lines]
    assert labels == ["$x_{1}$", "$x_{21}$", "$x_{22}$", "$x_{23}$", "$x_{31}$", "$x_{32}$"]


def test_plot_distance(obs_res, paper_x_star):
    fig, ax = plot_distance(obs_res, paper_x_star)
    assert isinstance(fig, Figure)
    assert len(ax.lines) == 1
    np.testing.assert_allclose(
        ax.lines[0].get_ydata(), np.maximum(obs_res.distance_to(paper_x_star), 1e-300)
    )
    assert ax.get_yscale() == "log"


# -- exports ---------------------------------------------------------------
HEADER = ["t"] + [f"x{c}" for c in range(1, 11)] + [f"v{c}" for c in range(1, 11)]


def test_to_csv_round_trip(obs_res, tmp_path):
    path = tmp_path / "run.csv"
    obs_res.to_csv(path)
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == HEADER
    assert len(rows) == N_POINTS + 1
    data = np.array(rows[1:], dtype=float)
    # floats are written with repr precision: the round trip is exact
    np.testing.assert_array_equal(data[:, 0], obs_res.t)
    np.testing.assert_array_equal(data[:, 1:11], obs_res.x)
    np.testing.assert_array_equal(data[:, 11:], obs_res.v)


def test_to_csv_with_estimates(dist_res, tmp_path):
    path = tmp_path / "est.csv"
    dist_res.to_csv(path, estimates=True)
    with open(path, newline="") as fh:
        reader = csv.reader(fh)
        header = next(reader)
        data = np.array(list(reader), dtype=float)
    assert header[:21] == HEADER
    col = {name: i for i, name in enumerate(header)}
    assert len(header) == 21 + 1 + 10 + 10 + 50  # consensus_error, xhat, y, z
    np.testing.assert_array_equal(data[:, col["xhat3"]], dist_res.xhat[:, 2])
    np.testing.assert_array_equal(data[:, col["y10"]], dist_res.y[:, 9])
    np.testing.assert_array_equal(data[:, col["z2_5"]], dist_res.z[:, 1, 4])
    # the recorded consensus error is max_i ‖z_i - x‖, computed here from z itself
    worst = np.max(np.linalg.norm(dist_res.z - dist_res.x[:, None, :], axis=2), axis=1)
    np.testing.assert_allclose(data[:, col["consensus_error"]], worst, rtol=1e-12, atol=1e-15)


def test_to_csv_bad_path(obs_res, tmp_path):
    with pytest.raises(ns.errors.InputError, match="path"):
        obs_res.to_csv(tmp_path / "no" / "such" / "dir" / "run.csv")


def test_to_dataframe(obs_res, dist_res):
    df = obs_res.to_dataframe()
    assert df.index.name == "t"
    assert list(df.columns) == HEADER[1:]
    np.testing.assert_array_equal(df.index.to_numpy(), obs_res.t)
    np.testing.assert_array_equal(df["x4"].to_numpy(), obs_res.x[:, 3])
    np.testing.assert_array_equal(df["v10"].to_numpy(), obs_res.v[:, 9])
    dfe = dist_res.to_dataframe(estimates=True)
    np.testing.assert_array_equal(dfe["z5_1"].to_numpy(), dist_res.z[:, 4, 0])


def test_to_dict(dist_res):
    d = dist_res.to_dict()
    assert set(d) == {"coords", "data_vars", "attrs"}
    np.testing.assert_array_equal(d["coords"]["t"], dist_res.t)
    np.testing.assert_array_equal(d["coords"]["coordinate"], np.arange(10))
    np.testing.assert_array_equal(d["coords"]["player"], np.arange(5))
    assert d["coords"]["owner"][0] == "coordinate"
    np.testing.assert_array_equal(d["coords"]["owner"][1], ref.PAPER_OWNER)
    dims, x = d["data_vars"]["x"]
    assert dims == ("t", "coordinate")
    np.testing.assert_array_equal(x, dist_res.x)
    dims, z = d["data_vars"]["z"]
    assert dims == ("t", "player", "coordinate")
    np.testing.assert_array_equal(z, dist_res.z)
    assert {"x", "v", "u", "w_hat", "xhat", "y", "z"} <= set(d["data_vars"])
    assert d["attrs"] == {"law": "distributed_filter", "k1": 4.0, "k2": 40.0, "k3": 200.0}
