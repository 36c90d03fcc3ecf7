"""``nashseek analyze --quick`` end to end, run once in this process (about 30 s CPU) for
the whole module.

The JSON is checked against the paper's game worked out here by hand: its
Jacobian from the costs of Section V, the ring graph's λ_min(L ⊗ I + A_0), and
the theorems' inequalities as printed.
"""

from __future__ import annotations

import contextlib
import io
import json
import math

import numpy as np
import pytest

import _reference as ref
from nashseek.cli import main
from nashseek.experiments.analyze import QUICK_CERTIFIED_RUNS

KINDS = ("observer", "filter", "distributed_observer", "distributed_filter")


@pytest.fixture(scope="module")
def analyze_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("analyze")
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        rc = main(["analyze", "--quick", "--out", str(out), "--map-points", "6", "--dpi", "50"])
    assert rc == 0
    (out / "printed.txt").write_text(printed.getvalue())
    return out


@pytest.fixture(scope="module")
def report(analyze_out):
    return json.loads((analyze_out / "analysis.json").read_text())


@pytest.fixture(scope="module")
def paper_constants():
    """m, h, L = max l_i, N, c, λ of the paper's example with the ring 1-2-3-4-5-1."""
    H = ref.paper_H()
    m = np.linalg.eigvalsh((H + H.T) / 2).min()
    h = np.linalg.norm(H, 2)
    L = max(np.linalg.norm(H[2 * i : 2 * i + 2], 2) for i in range(5))
    N = 5
    Adj = np.zeros((N, N))
    for i in range(N):
        Adj[i, (i + 1) % N] = Adj[(i + 1) % N, i] = 1.0
    Lap = np.diag(Adj.sum(1)) - Adj
    owner = np.repeat(np.arange(N), 2)
    A0 = np.diag([Adj[i, owner[j]] for i in range(N) for j in range(10)])
    lam = np.linalg.eigvalsh(np.kron(Lap, np.eye(10)) + A0).min()
    c = h * math.sqrt(N) * L + 1
    return {"m": m, "h": h, "L": L, "N": N, "c": c, "lam": lam, "H": H}


def _holds(kind, g, eps, C):
    """The paper's theorem for ``kind``, verbatim, at gains g and constants ε."""
    m, h, L, N, lam = C["m"], C["h"], C["L"], C["N"], C["lam"]
    rN = math.sqrt(N)
    c = h * rN * L + 1
    if kind == "observer":  # Theorem 1
        e1, e2 = eps["epsilon1"], eps["epsilon2"]
        return (
            g["k1"] > e2 * (2 * e1 * h + c) / (e1 * (2 * e2 - 1))
            and 0 < e1 < 2 * m / c
            and e2 > 0.5
        )
    if kind == "filter":  # Theorem 2
        e = eps["epsilon"]
        return g["k1"] > h + e * c / 2 and g["k2"] > g["k1"] and e > c / (2 * m)
    if kind == "distributed_observer":  # Theorem 3 / Lemma 1
        e1, e2, e3 = eps["epsilon1"], eps["epsilon2"], eps["epsilon3"]
        k1, k4 = g["k1"], g["k4"]
        return (
            k1 > 2 * e3 / (2 * e3 - 1) * (h + c / (2 * e1) + (rN + L) / 2)
            and k4 > rN / (2 * lam) + N * L / (2 * e2 * lam) + k1**2 * L / (2 * lam)
            and c * e1 / 2 + N * L * e2 / 2 < m
            and e3 > 0.5
            and e1 > 0
            and e2 > 0
        )
    k1, k2, k3 = g["k1"], g["k2"], g["k3"]  # Theorem 4
    A = np.array([[m, -c / 2], [-c / 2, k1 - h]])
    mu = min(np.linalg.eigvalsh(A).min(), k2 - k1)
    return (
        k1 > c**2 / (4 * m) + h
        and k2 > k1
        and k3 > (2 * k1 * L + rN + N * L) ** 2 / (4 * mu * lam)
    )


@pytest.mark.slow
def test_files_written(analyze_out):
    for kind in KINDS:
        for ext in ("png", "pdf"):
            p = analyze_out / f"stability_map_{kind}.{ext}"
            assert p.is_file() and p.stat().st_size > 1000, p
    for ext in ("png", "pdf"):
        assert (analyze_out / f"convergence.{ext}").stat().st_size > 1000
    assert (analyze_out / "convergence.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (analyze_out / "stability_map_observer.pdf").read_bytes()[:5] == b"%PDF-"


@pytest.mark.slow
def test_constants_and_graph(report, paper_constants):
    C = paper_constants
    K = report["constants"]
    # exact for the affine game: dense LAPACK on the same matrix, 1e-10 relative
    np.testing.assert_allclose(K["m"], C["m"], rtol=1e-10)
    np.testing.assert_allclose(K["h"], C["h"], rtol=1e-10)
    np.testing.assert_allclose(max(K["l"]), C["L"], rtol=1e-10)
    np.testing.assert_allclose(K["c"], C["c"], rtol=1e-10)
    np.testing.assert_allclose(K["lambda_min"], C["lam"], rtol=1e-10)
    assert K["N"] == 5 and K["exact"] is True
    assert sorted(map(tuple, report["graph_edges"])) == [(0, 1), (0, 4), (1, 2), (2, 3), (3, 4)]
    # the Nash equilibrium solves A x = -b (b from the costs), and rounds to the paper's
    b = np.array([1.0, 1.0, 2.0, 3.0, 2.0, 2.0, 4.0, 4.0, 6.0, 6.0])
    x_star = np.array(report["nash_equilibrium"])
    np.testing.assert_allclose(C["H"] @ x_star + b, 0.0, atol=1e-12)
    paper_ne = [-0.363, -0.235, -0.307, -0.426, -0.227, -0.206, -0.329, -0.347, -0.370, -0.372]
    # printed with 3 decimals (truncated, not rounded, in two entries: -0.3636 -> -0.363)
    np.testing.assert_allclose(x_star, paper_ne, rtol=0, atol=1e-3)
    assert set(report["laws"]) == set(KINDS)


@pytest.mark.slow
@pytest.mark.parametrize("kind", KINDS)
def test_law_report(report, paper_constants, kind):
    C = paper_constants
    la = report["laws"][kind]
    m, h, L, N, c, lam = (C[k] for k in ("m", "h", "L", "N", "c", "lam"))
    rN = math.sqrt(N)
    cert = la["certified"]["gains"]
    mins = la["certified_minimum_gains"]
    # certified minimum gains: the theorems' binding bounds, derived by hand
    # (see test_analysis_theorems.py); 1e-9 relative covers rounding
    if kind in ("observer", "filter", "distributed_filter"):
        np.testing.assert_allclose(mins["k1"], h + c**2 / (4 * m), rtol=1e-9)
    if kind in ("filter", "distributed_filter"):
        np.testing.assert_allclose(mins["k2"], cert["k1"], rtol=1e-12)
    if kind == "distributed_observer":
        np.testing.assert_allclose(mins["k1"], h + (rN + L) / 2 + c**2 / (4 * m), rtol=1e-9)
        a = cert["k1"] - h - (rN + L) / 2
        k4_min = rN / 2 + cert["k1"] ** 2 * L / 2 + (N * L) ** 2 / (4 * (m - c**2 / (4 * a)))
        np.testing.assert_allclose(mins["k4"], k4_min / lam, rtol=1e-9)
    if kind == "distributed_filter":
        k1, k2 = cert["k1"], cert["k2"]
        A = np.array([[m, -c / 2], [-c / 2, k1 - h]])
        mu = min(np.linalg.eigvalsh(A).min(), k2 - k1)
        np.testing.assert_allclose(
            mins["k3"], (2 * k1 * L + rN + N * L) ** 2 / (4 * mu * lam), rtol=1e-9
        )
    assert all(0 < v < math.inf for v in mins.values())
    # the certified gains exceed those bounds and satisfy the theorem with the
    # reported ε, plugged into the printed inequalities
    assert all(cert[k] > v for k, v in mins.items())
    assert _holds(kind, cert, la["certified"]["epsilons"], C)
    # the reproduce defaults are far from certified, yet stable
    d = la["defaults"]
    assert d["satisfies_theorem"] is False
    assert d["why_not"]
    # independent reason: every theorem needs k1 > h (each right side exceeds h)
    assert d["gains"]["k1"] < h
    assert d["spectral_abscissa"] < 0 and d["rate"] == -d["spectral_abscissa"]
    # tuning beats the defaults and the certified gains are stable too
    assert la["tuned"]["rate"] > d["rate"] > 0
    assert la["certified"]["spectral_abscissa"] < 0
    # every simulation converged: over t1 = 10 at rates >= 1.4, ‖x - x*‖ falls
    # below 1e-6 (observed <= 5e-9 for the defaults, ~1e-10 for the others). --quick
    # simulates the certified gains of the stiffest law only (QUICK_CERTIFIED_RUNS);
    # the others say which solver they would use, and that they were skipped
    simulated = ("default", "tuned", "certified") if kind in QUICK_CERTIFIED_RUNS else (
        "default", "tuned")  # fmt: skip
    for label in simulated:
        sim = la["simulations"][label]
        assert sim["final_x_error"] < 1e-6, (label, sim)
    if kind not in QUICK_CERTIFIED_RUNS:
        assert set(la["simulations"]["certified"]) == {"solver", "skipped"}
    assert "kvaerno5" in la["simulations"]["certified"]["solver"].lower()


def test_quick_still_simulates_the_stiffest_certified_gains():
    assert QUICK_CERTIFIED_RUNS == ("distributed_filter",)  # consensus gains near 1e13


@pytest.mark.slow
def test_the_table_says_which_certified_runs_were_skipped(analyze_out):
    lines = (analyze_out / "printed.txt").read_text().splitlines()
    for kind in KINDS:
        (line,) = [x for x in lines if x.startswith(f"  {kind}: certified run")]
        if kind in QUICK_CERTIFIED_RUNS:
            assert line.startswith(f"  {kind}: certified run used stiff:"), line
        else:
            assert "certified run skipped (--quick simulates" in line, line
        assert "Kvaerno5" in line, line
