"""`nashseek reproduce --animate --out DIR`, end to end (run once for the module: ~25 s)."""

from __future__ import annotations

import contextlib
import csv
import io
import json

import networkx as nx
import numpy as np
import pytest
import scipy.integrate
from PIL import Image

import _reference as ref
from nashseek import cli
from nashseek.experiments import paper
from nashseek.experiments.reference import ReferenceLaw
from nashseek.laws import LAWS as REGISTRY

pytestmark = pytest.mark.slow

LAWS = ("observer", "filter", "distributed_observer", "distributed_filter")
GAIN_NAMES = {
    "observer": {"k1", "k2", "k3"},
    "filter": {"k1", "k2"},
    "distributed_observer": {"k1", "k2", "k3", "k4"},
    "distributed_filter": {"k1", "k2", "k3"},
}
HEADER = ["t"] + [f"x{c}" for c in range(1, 11)] + [f"v{c}" for c in range(1, 11)]


#: The animations' most frames here (the default's, up to 120 frames each drawn alike,
#: take a quarter of a minute)
FRAMES = 3


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    """``nashseek reproduce --animate --out OUT``: every file of the report, and the
    animations (at most FRAMES frames each)."""
    out = tmp_path_factory.mktemp("reproduce") / "out"
    buf = io.StringIO()
    with pytest.MonkeyPatch.context() as patch, contextlib.redirect_stdout(buf):
        patch.setattr(paper, "ANIMATION_FRAMES", FRAMES)
        rc = cli.main(["reproduce", "--animate", "--out", str(out)])
    return rc, out, buf.getvalue()


@pytest.fixture(scope="module")
def summary(reproduced):
    _, out, _ = reproduced
    return json.loads((out / "summary.json").read_text())


def read_csv(path):
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array(rows[1:], dtype=float)


def test_exit_code_and_report(reproduced):
    rc, _, stdout = reproduced
    assert rc == 0
    for law in LAWS:
        assert law in stdout


@pytest.mark.parametrize(
    "stem",
    [f"{law}_{what}" for law in LAWS for what in ("positions", "velocities", "plane")]
    + ["graph", "distance"],
)
def test_figures(reproduced, stem):
    _, out, _ = reproduced
    png = (out / f"{stem}.png").read_bytes()
    pdf = (out / f"{stem}.pdf").read_bytes()
    assert png.startswith(b"\x89PNG\r\n\x1a\n") and len(png) > 5000
    assert pdf.startswith(b"%PDF") and len(pdf) > 1000


def test_animate_writes_a_gif_per_law_and_no_partial_file(reproduced):
    _, out, _ = reproduced
    assert paper.ANIMATION_FRAMES >= 30  # the default (the files here have at most FRAMES)
    for law in LAWS:
        with Image.open(out / f"{law}.gif") as im:
            assert im.format == "GIF" and im.n_frames == FRAMES  # min(saved times, the cap)
        assert (out / f"{law}_plane.png").read_bytes().startswith(b"\x89PNG")
        assert (out / f"{law}_plane.pdf").read_bytes().startswith(b"%PDF")
    assert not list(out.parent.glob(".*partial*"))
    assert not list(out.glob(".*partial*"))


@pytest.mark.parametrize("law", LAWS)
def test_csv(reproduced, summary, law):
    _, out, _ = reproduced
    header, data = read_csv(out / f"{law}.csv")
    assert header == HEADER
    t = data[:, 0]
    assert t[0] == 0.0 and t[-1] == pytest.approx(10.0)
    assert np.all(np.diff(t) > 0)
    assert np.max(np.diff(t)) <= 0.05 + 1e-12  # rows at least every 0.05 time units
    np.testing.assert_array_equal(data[0, 1:11], ref.PAPER_X0)  # the paper's x(0)
    np.testing.assert_array_equal(data[0, 11:], 0.0)  # v(0) = 0
    # the CSV's last row is the summary's final state
    np.testing.assert_array_equal(data[-1, 1:11], summary["runs"][law]["final_x"])
    np.testing.assert_array_equal(data[-1, 11:], summary["runs"][law]["final_v"])
    np.testing.assert_allclose(data[-1, 1:11], ref.paper_ne(), atol=1e-4)


def test_summary_structure(summary):
    assert set(summary) == {"nash_equilibrium", "graph_edges", "x0", "runs"}
    assert set(summary["runs"]) == set(LAWS)
    for law, run in summary["runs"].items():
        assert set(run) == {"gains", "t1", "final_x", "final_v", "x_error", "v_norm"}, law
        assert set(run["gains"]) == GAIN_NAMES[law]
        assert all(g > 0 for g in run["gains"].values())
        assert run["t1"] == pytest.approx(10.0)
        assert len(run["final_x"]) == len(run["final_v"]) == 10


def test_summary_values(summary):
    x_star = ref.paper_ne()  # independent linear solve
    np.testing.assert_allclose(summary["nash_equilibrium"], x_star, atol=1e-9)
    np.testing.assert_allclose(summary["nash_equilibrium"], ref.PAPER_NE_PUBLISHED, atol=1e-3)
    assert summary["x0"] == ref.PAPER_X0.tolist()
    edges = [tuple(e) for e in summary["graph_edges"]]
    g = nx.Graph(edges)
    assert set(g.nodes) == set(range(5)) and nx.is_connected(g)
    for law, run in summary["runs"].items():
        fx, fv = np.array(run["final_x"]), np.array(run["final_v"])
        assert run["x_error"] < 1e-4 and run["v_norm"] < 1e-4, law
        assert run["x_error"] == pytest.approx(np.linalg.norm(fx - x_star), rel=1e-6, abs=1e-12)
        assert run["v_norm"] == pytest.approx(np.linalg.norm(fv), rel=1e-12)


@pytest.mark.parametrize("law", LAWS)
def test_final_state_agrees_with_hand_integration(summary, law):
    """Rebuild each run from the gains and graph the summary reports, integrate the
    paper's equations by hand (DOP853, 1e-10: errors near 1e-9, far below the 1e-6
    compared) and compare the final state."""
    run = summary["runs"][law]
    A = np.zeros((5, 5))
    for i, j in summary["graph_edges"]:
        A[i, j] = A[j, i] = 1.0
    built = REGISTRY[law](**run["gains"])
    hand = ReferenceLaw(built, ref.paper_player_gradients, ref.PAPER_OWNER, A)
    sol = scipy.integrate.solve_ivp(
        hand.rhs,
        (0.0, run["t1"]),
        hand.initial(ref.PAPER_X0),
        method="DOP853",
        rtol=1e-10,
        atol=1e-10,
    )
    final = hand.unpack(sol.y[:, -1])
    np.testing.assert_allclose(run["final_x"], final["x"], atol=1e-6)
    np.testing.assert_allclose(run["final_v"], final["v"], atol=1e-6)


def test_cli_usage_errors():
    with pytest.raises(SystemExit) as info, contextlib.redirect_stderr(io.StringIO()):
        cli.main([])
    assert info.value.code == 2
    with pytest.raises(SystemExit) as info, contextlib.redirect_stdout(io.StringIO()) as out:
        cli.main(["--version"])
    assert info.value.code == 0
    assert "nashseek" in out.getvalue()
