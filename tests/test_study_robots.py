"""``nashseek study robots --quick``: it runs, writes its four figures and study.json, and
its numbers agree with the analysis and with each other."""

from __future__ import annotations

import json

import numpy as np
import pytest

import nashseek as ns
from nashseek import cli
from nashseek.experiments import robots_study
from test_studies import FIGURES as STUDY_FIGURES  # noqa: E402

FIGURES = STUDY_FIGURES["robots"]


@pytest.mark.slow
def test_robots_study_quick(tmp_path, capsys):
    out = tmp_path / "robots"
    assert cli.main(["study", "robots", "--quick", "--out", str(out), "--dpi", "40"]) == 0
    assert f"wrote {2 * len(FIGURES) + 1} files" in capsys.readouterr().out
    for stem in FIGURES:
        assert (out / f"{stem}.png").stat().st_size > 0
    data = json.loads((out / "study.json").read_text())
    assert data["study"] == "robots"
    ways = data["distance"]
    ideal, torque, passive = (ways[w] for w in robots_study.WAYS)
    # the exact computed torque linearises to the idealisation: one abscissa
    assert abs(torque["abscissa"] - ideal["abscissa"]) < 1e-9
    for way in ways.values():  # (quick: t1 = 10 at rates near 0.4, from 1.2 away)
        assert way["final"] < 5e-2 and way["abscissa"] < 0
    # the model sweep's exact model is the distance run
    scale = data["model_error"]["scales"].index(1.0)
    for name, value in ((robots_study.WAYS[1], torque), (robots_study.WAYS[2], passive)):
        assert data["model_error"]["final"][name][scale] == pytest.approx(value["final"], rel=1e-6)
    # an arm holds itself against gravity: its torque at rest is G(q*), far above the
    # idealisation's acceleration there
    x_star = np.asarray(data["x_star"])
    hold = max(float(np.max(np.abs(arm.gravity(x_star[2 * k : 2 * k + 2]))))
               for k, arm in enumerate(robots_study.team(n_arms=3)))  # fmt: skip
    assert torque["peak_input"] >= hold


def test_wrapped_distance_treats_a_full_turn_as_no_move():
    q_star = np.array([0.5, 1.7])
    np.testing.assert_allclose(robots_study.wrapped_distance(q_star + 2 * np.pi, q_star), 0,
                               atol=1e-12)  # fmt: skip
    np.testing.assert_allclose(robots_study.wrapped_distance(q_star + [0.3, -0.4], q_star), 0.5)
    assert "robots" in ns.experiments.studies.STUDIES
