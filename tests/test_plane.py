"""The sensors in their plane: plot_plane and animate (`nashseek reproduce --animate`, whose
files test_cli_reproduce.py checks: its one reproduce run animates).

Every test takes its runs from one ``paper.run()`` (the paper's example, t1 = 10);
animations are drawn at a small dpi to stay fast.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from matplotlib.collections import LineCollection
from PIL import Image

import nashseek as ns
from nashseek.errors import InputError
from nashseek.experiments import paper
from nashseek.plotting import animate, plot_plane


@pytest.fixture(scope="module")
def example():
    return paper.run()


@pytest.fixture(scope="module")
def dist_res(example):
    return example.results["distributed_filter"]


def _by_gid(ax, prefix):
    return {a.get_gid(): a for a in ax.get_children() if (a.get_gid() or "").startswith(prefix)}


def _links(ax):
    return [c for c in ax.collections if isinstance(c, LineCollection) and c.get_gid() == "links"]


def _blocks(res):
    return [res.game.block(i) for i in range(res.game.n_players)]


# -- plot_plane ----------------------------------------------------------------
@pytest.mark.slow
def test_plane_paths_markers_and_nash(dist_res, example, tmp_path):
    fig, ax = plot_plane(dist_res, x_star=example.x_star)
    blocks = _blocks(dist_res)
    paths, starts = _by_gid(ax, "path-"), _by_gid(ax, "start-")
    ends, stars = _by_gid(ax, "end-"), _by_gid(ax, "nash-")
    assert len(paths) == len(starts) == len(ends) == len(stars) == 5
    for i, b in enumerate(blocks):
        p = str(i + 1)
        np.testing.assert_array_equal(paths[f"path-{p}"].get_xydata(), dist_res.x[:, b])
        np.testing.assert_array_equal(starts[f"start-{p}"].get_xydata()[0], dist_res.x[0, b])
        np.testing.assert_array_equal(ends[f"end-{p}"].get_xydata()[0], dist_res.x[-1, b])
        np.testing.assert_array_equal(stars[f"nash-{p}"].get_xydata()[0], example.x_star[b])
        # one colour per player; hollow start, filled end
        color = paths[f"path-{p}"].get_color()
        assert starts[f"start-{p}"].get_markeredgecolor() == color
        assert starts[f"start-{p}"].get_markerfacecolor() == "white"
        assert ends[f"end-{p}"].get_markerfacecolor() == color
    assert len({paths[f"path-{i}"].get_color() for i in range(1, 6)}) == 5
    assert ax.get_aspect() == 1.0
    assert ax.get_xlabel() and ax.get_ylabel()
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels[:5] == ["1", "2", "3", "4", "5"] and len(labels) <= 9
    fig.savefig(tmp_path / "plane.png", dpi=40)
    assert (tmp_path / "plane.png").read_bytes().startswith(b"\x89PNG")


@pytest.mark.slow
def test_plane_links(dist_res):
    ring = dist_res.graph
    _, ax = plot_plane(dist_res)  # result.graph (the ring), at the final positions
    (links,) = _links(ax)
    segments = links.get_segments()
    assert len(segments) == len(ring.edges) == 5
    for seg, (i, j) in zip(segments, ring.edges, strict=True):
        bi, bj = dist_res.game.block(i), dist_res.game.block(j)
        np.testing.assert_array_equal(seg, [dist_res.x[-1, bi], dist_res.x[-1, bj]])
    _, ax = plot_plane(dist_res, links="start", graph=ns.Graph.complete(5))
    (links,) = _links(ax)
    assert len(links.get_segments()) == 10
    i, j = ns.Graph.complete(5).edges[0]
    np.testing.assert_array_equal(
        links.get_segments()[0],
        [dist_res.x[0, dist_res.game.block(i)], dist_res.x[0, dist_res.game.block(j)]],
    )
    _, ax = plot_plane(dist_res, links=None)
    assert _links(ax) == []
    # a switching schedule has no single edge set: no links unless a graph is given
    schedule = ns.GraphSchedule.periodic([ring, ns.Graph.path(5)], 1.0)
    _, ax = plot_plane(dataclasses.replace(dist_res, graph=schedule))
    assert _links(ax) == []
    _, ax = plot_plane(dataclasses.replace(dist_res, graph=None), graph=ring)
    assert len(_links(ax)[0].get_segments()) == 5


def test_plane_on_given_axes(dist_res):
    fig, ax = ns.plotting.new_axes()
    fig2, ax2 = plot_plane(dist_res, ax=ax, title="")
    assert fig2 is fig and ax2 is ax and ax.get_title() == ""


def test_plane_needs_2d_actions(dist_res):
    game = ns.games.random_quadratic_game([1, 1, 1, 1, 1, 1, 1, 1, 1, 1], seed=0)
    one_d = dataclasses.replace(dist_res, game=game)
    msg = r"plot_plane needs every player to have a 2-D action; this game has dims \(1, 1,"
    with pytest.raises(InputError, match=msg):
        plot_plane(one_d)
    with pytest.raises(InputError, match=r"animate needs every player to have a 2-D action"):
        animate(one_d, "never.gif")


def test_plane_bad_arguments(dist_res):
    with pytest.raises(InputError, match="links must be"):
        plot_plane(dist_res, links="middle")
    with pytest.raises(InputError, match="result must be a SimulationResult"):
        plot_plane(dist_res.x)
    with pytest.raises(InputError, match="x_star"):
        plot_plane(dist_res, x_star=[0.0, 1.0])
    with pytest.raises(InputError, match="graph has 4 players"):
        plot_plane(dist_res, graph=ns.Graph.ring(4))
    schedule = ns.GraphSchedule.periodic([ns.Graph.ring(5)], 1.0)
    with pytest.raises(InputError, match="graph must be a nashseek Graph"):
        plot_plane(dist_res, graph=schedule)


# -- animate ---------------------------------------------------------------------
def test_animate_gif_frames(dist_res, example, tmp_path, capsys):
    path = tmp_path / "sensors.gif"
    out = animate(dist_res, path, frames=30, x_star=example.x_star, dpi=30, progress=True)
    assert out == path
    with Image.open(path) as im:
        assert im.format == "GIF" and im.n_frames == 30
        assert im.size == (int(6.4 * 30), int(4.8 * 30))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sensors.gif"]  # no partial file
    assert "30/30" in capsys.readouterr().err  # the progress bar


def test_animate_bad_arguments_write_nothing(dist_res, tmp_path):
    for kwargs, match in [
        ({"fps": 0}, "fps must be an integer >= 1"),
        ({"fps": 2.5}, "fps must be an integer"),
        ({"dpi": 0}, "dpi must be an integer >= 1"),
        ({"frames": 0}, "frames must be an integer >= 1"),
        ({"frames": len(dist_res.t) + 1}, "frames must be <= the number of saved times"),
        ({"progress": "yes"}, "progress must be True or False"),
    ]:
        with pytest.raises(InputError, match=match):
            animate(dist_res, tmp_path / "a.gif", **kwargs)
    for name in ("a.png", "a", "a.avi"):
        with pytest.raises(InputError, match=r"path must end in \.gif or \.mp4"):
            animate(dist_res, tmp_path / name)
    with pytest.raises(InputError, match="does not exist"):
        animate(dist_res, tmp_path / "missing" / "a.gif")
    assert list(tmp_path.iterdir()) == []


def test_animate_mp4_without_ffmpeg(dist_res, tmp_path, monkeypatch):
    from matplotlib import animation

    monkeypatch.setattr(animation.writers, "is_available", lambda name: False)
    with pytest.raises(InputError, match=r"needs ffmpeg.*\.gif"):
        animate(dist_res, tmp_path / "a.mp4")
    assert list(tmp_path.iterdir()) == []


def test_animate_failure_leaves_no_file(dist_res, tmp_path, monkeypatch):
    from matplotlib import animation

    target = tmp_path / "a.gif"
    target.write_bytes(b"old")
    calls = []

    def failing_grab(self, **kwargs):
        calls.append(1)
        if len(calls) > 3:
            raise RuntimeError("disk full")
        return original(self, **kwargs)

    original = animation.PillowWriter.grab_frame
    monkeypatch.setattr(animation.PillowWriter, "grab_frame", failing_grab)
    with pytest.raises(RuntimeError, match="disk full"):
        animate(dist_res, target, frames=10, dpi=20)
    assert target.read_bytes() == b"old"  # the old file is untouched
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.gif"]

    def failing_finish(self):
        self._frames[0].save(self.outfile, format="GIF")  # a partial file, then the error
        raise OSError("no space left")

    calls.clear()
    monkeypatch.setattr(animation.PillowWriter, "grab_frame", original)
    monkeypatch.setattr(animation.PillowWriter, "finish", failing_finish)
    with pytest.raises(OSError, match="no space left"):
        animate(dist_res, tmp_path / "b.gif", frames=5, dpi=20)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.gif"]


# -- nashseek reproduce --animate: test_cli_reproduce.py (its one reproduce run animates)
def test_save_validates_animate(example, tmp_path):
    with pytest.raises(InputError, match="animate must be True or False"):
        paper.save(example, tmp_path / "out", animate="yes")
    assert not (tmp_path / "out").exists()
