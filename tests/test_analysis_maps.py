"""Stability maps (``ns.analysis.stability_map``): α over a grid of two gains,
with the theorem-certified region."""

from __future__ import annotations

import io
import math

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

import nashseek as ns  # noqa: E402


@pytest.fixture(scope="module")
def filter_map(g3):
    # k1 and k2 on 0.1, 1, ..., 1e4; fixed gains: none (the filter law has two)
    return ns.analysis.stability_map(
        g3,
        "filter",
        n=6,
        x_range=(0.1, 1e4),
        y_range=(0.1, 1e4),
        points={"mine": {"k1": 1, "k2": 2}},
    )


@pytest.fixture(scope="module")
def dobs_map(g4, graph4):
    # k1 on 10 ... 1e5, k4 on 1 ... 1e14; k2, k3 fixed at the reproduce defaults
    return ns.analysis.stability_map(
        g4,
        "distributed_observer",
        graph4,
        n=5,
        x_range=(10.0, 1e5),
        y_range=(1.0, 1e14),
        gains={"k2": 10.0, "k3": 20.0},
    )


def _theorem_bound_12(game):
    """h + c²/(4m), the Theorem 1-2 bound on k1, from NumPy on A."""
    A = np.asarray(game.A)
    m = np.linalg.eigvalsh((A + A.T) / 2).min()
    h = np.linalg.norm(A, 2)
    L = max(np.linalg.norm(A[i : i + 1], 2) for i in range(game.n))  # scalar players
    c = h * math.sqrt(game.n_players) * L + 1
    return h + c**2 / (4 * m)


def test_filter_map_shape_and_grid(filter_map):
    M = filter_map
    assert (M.kind, M.x_name, M.y_name) == ("filter", "k1", "k2")
    assert M.abscissa.shape == (6, 6)
    assert M.certified.shape == (6, 6) and M.certified.dtype == bool
    np.testing.assert_allclose(M.x_values, 10.0 ** np.arange(-1, 5), rtol=1e-12)
    np.testing.assert_allclose(M.y_values, 10.0 ** np.arange(-1, 5), rtol=1e-12)
    assert np.all(np.isfinite(M.abscissa))
    assert M.stable_fraction == np.mean(M.abscissa < 0)


def test_filter_map_certified_region(filter_map, g3):
    M = filter_map
    B = _theorem_bound_12(g3)  # ≈ 20.7 for this game
    assert 10 < B < 100
    for j, k2 in enumerate(M.y_values):
        for i, k1 in enumerate(M.x_values):
            law = ns.filter_based(k1=float(k1), k2=float(k2))
            expected = ns.analysis.theorem_conditions(g3, law).satisfied
            assert M.certified[j, i] == expected, (k1, k2)
            # Theorem 2 by hand: k1 > h + c²/(4m) and k2 > k1 (strict: the
            # diagonal k2 == k1 of this grid is not certified)
            assert expected == (k1 > B and k2 > k1)
    assert M.certified.any() and not M.certified.all()
    assert not np.diag(M.certified).any()


def test_filter_map_abscissa_cells(filter_map, g3):
    M = filter_map
    for j, i in [(0, 0), (2, 3), (5, 1), (4, 4)]:
        law = ns.filter_based(k1=float(M.x_values[i]), k2=float(M.y_values[j]))
        # the map's fast path (structured spectrum, H's eigenvalues computed
        # once) against the full computation: same polynomials, rounding only
        np.testing.assert_allclose(
            M.abscissa[j, i], ns.analysis.spectral_abscissa(g3, law), rtol=1e-9, atol=1e-12
        )


def test_distributed_map_certified_cells(dobs_map, g4, graph4):
    M = dobs_map
    assert M.abscissa.shape == (5, 5)
    assert (M.x_name, M.y_name) == ("k1", "k4")
    assert M.gains["k2"] == 10.0 and M.gains["k3"] == 20.0
    K = ns.analysis.game_constants(g4)
    for j, k4 in enumerate(M.y_values):
        for i, k1 in enumerate(M.x_values):
            law = ns.distributed_observer_based(k1=float(k1), k2=10.0, k3=20.0, k4=float(k4))
            res = ns.analysis.theorem_conditions(g4, law, graph4, constants=K)
            assert M.certified[j, i] == res.satisfied, (k1, k4)
    # the grid straddles both bounds: some cells certified, some not
    assert M.certified.any() and not M.certified.all()
    # certification is monotone in k4 (the k4 bound does not depend on k4)
    assert np.all(np.diff(M.certified.astype(int), axis=0) >= 0)
    # spot-check α at a moderate cell against the dense eigenvalues
    j, i = 1, 1  # k1 = 100, k4 ≈ 3.2e3
    law = ns.distributed_observer_based(
        k1=float(M.x_values[i]), k2=10.0, k3=20.0, k4=float(M.y_values[j])
    )
    np.testing.assert_allclose(
        M.abscissa[j, i], ns.analysis.spectral_abscissa(g4, law, graph4), rtol=1e-9
    )


def test_plot_returns_figure_and_axes(filter_map, dobs_map):
    for M in (filter_map, dobs_map):
        fig, ax = ns.plotting.plot_stability_map(M)
        assert isinstance(fig, Figure) and isinstance(ax, Axes)
        assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
        fig.savefig(io.BytesIO(), format="png", dpi=40)  # renders without error
    fig = Figure()
    ax0 = fig.add_subplot()
    fig2, ax = ns.plotting.plot_stability_map(filter_map, ax=ax0, title="given")
    assert fig2 is fig and ax is ax0 and ax.get_title() == "given"


def test_to_dict(filter_map):
    d = filter_map.to_dict()
    assert np.array(d["abscissa"]).shape == (6, 6)
    assert np.array(d["certified"]).shape == (6, 6)
    assert d["x"] == "k1" and d["y"] == "k2"


def test_map_bad_input(g3):
    with pytest.raises(ns.errors.InputError, match="kind"):
        ns.analysis.stability_map(g3, "bogus")
    with pytest.raises(ns.errors.InputError, match="k9"):
        ns.analysis.stability_map(g3, "observer", x="k9")
    with pytest.raises(ns.errors.InputError, match="k9"):
        ns.analysis.stability_map(g3, "observer", gains={"k9": 1.0})
    with pytest.raises(ns.errors.InputError, match="different"):
        ns.analysis.stability_map(g3, "observer", x="k2", y="k2")
    with pytest.raises(ns.errors.InputError, match="different"):
        ns.analysis.stability_map(g3, "velocity_feedback")  # a single gain: no 2-D map
    with pytest.raises(ns.errors.InputError, match="n must"):
        ns.analysis.stability_map(g3, "observer", n=1)
    with pytest.raises(ns.errors.InputError, match="x_range"):
        ns.analysis.stability_map(g3, "observer", x_range=(0.0, 1.0))
