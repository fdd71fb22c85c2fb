"""The figure helpers: one style, planar views, running means, titles without paths."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from tendonlab.plotting import STYLE, new_figure, plane_axes, running_mean, save, short_label, styled, views


def test_the_style_is_package_data_and_is_restored_after_a_figure(tmp_path):
    import matplotlib

    assert STYLE.is_file() and STYLE.suffix == ".mplstyle"
    before = dict(matplotlib.rcParams)
    seen = {}

    @styled
    def draw(path):
        seen["grid"] = matplotlib.rcParams["axes.grid"]
        fig = new_figure((2, 2))
        fig.add_subplot().plot([0, 1])
        return save(fig, path)

    assert draw(tmp_path / "f.png").stat().st_size > 500
    assert seen["grid"] is True  # the style's setting while drawing
    assert matplotlib.rcParams["axes.grid"] == before["axes.grid"]


def test_running_mean_gives_one_value_per_window():
    # Parallel environments: episodes ending at the same step share one window (no sawtooth).
    t = np.repeat([100.0, 200.0, 300.0, 400.0], 8)
    y = np.tile(np.arange(8.0), 4) + np.repeat([0.0, 10.0, 20.0, 30.0], 8)
    centres, means = running_mean(t, y, bins=4)
    assert_allclose(centres, [100, 200, 300, 400])
    assert_allclose(means, [3.5, 13.5, 23.5, 33.5])
    assert np.all(np.diff(means) > 0)
    _, geo = running_mean(np.array([1.0, 1.0]), np.array([1.0, 100.0]), bins=3, geometric=True)
    assert_allclose(geo, [10.0])
    with pytest.raises(ValueError, match="must be \\(N,\\) of one length"):
        running_mean(np.zeros(3), np.zeros(4))


def test_plane_of_a_horizontal_circle_is_the_robot_frame_xy():
    phi = np.linspace(0, 2 * np.pi, 50, endpoint=False)
    circle = np.column_stack([30 * np.cos(phi), 30 * np.sin(phi), np.full(50, 95.0) + 0.5 * np.sin(3 * phi)])
    origin, axes, names = plane_axes(circle)
    assert names == ("x", "y", "z")
    assert_allclose(axes, np.eye(3))
    assert origin[2] == pytest.approx(95.0)


def test_plane_of_a_tilted_circle_is_its_own_and_right_handed():
    phi = np.linspace(0, 2 * np.pi, 50, endpoint=False)
    c, s = np.cos(np.radians(40)), np.sin(np.radians(40))
    circle = np.column_stack([30 * np.cos(phi), 30 * np.sin(phi) * c, 30 * np.sin(phi) * s])
    _, axes, names = plane_axes(circle)
    assert names == ("u", "v", "w")
    assert_allclose(axes @ axes.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(axes) == pytest.approx(1.0)
    assert_allclose(np.abs(axes[2]), [0.0, s, c], atol=1e-9)  # the normal of the tilted plane


def test_titles_lose_their_paths():
    assert short_label("twin:/data/armlab/measured.csv?noise=0.1") == "twin:measured.csv?noise=0.1"
    assert short_label("Workspace of cc:../runs/cal.json, 0.5 mm grid") == "Workspace of cc:cal.json, 0.5 mm grid"
    assert short_label("bench:tcp://localhost:5000") == "bench:tcp://localhost:5000"


def test_views_name_the_value_their_colour_means(tmp_path):
    pts = np.random.default_rng(0).normal(size=(50, 3))
    with pytest.raises(ValueError, match="name it with colourbar="):
        views(tmp_path / "v.png", [(pts, "", {"c": pts[:, 2]})], title="t")
    assert views(tmp_path / "v.png", [(pts, "", {"c": pts[:, 2]})], title="t", colourbar="z [mm]").stat().st_size > 1000
