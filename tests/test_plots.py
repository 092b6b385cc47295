"""The shared figure vocabulary (visnav.plots) draws what it is given."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from visnav import plots  # noqa: E402


def test_show_image_rgb_and_scalar():
    fig, (a, b) = plt.subplots(1, 2)
    rgb = np.zeros((4, 5, 3), np.uint8)
    im = plots.show_image(a, rgb, "rgb")
    assert im.get_array().shape == (4, 5, 3) and a.get_title() == "rgb" and not a.axison
    im = plots.show_image(b, np.linspace(0, 1, 20).reshape(4, 5), "", cmap="jet", vmin=0, vmax=1)
    assert im.get_cmap().name == "jet" and im.get_clim() == (0, 1) and b.get_title() == ""
    a.set_title("plain")
    plots.show_image(b, rgb, "default size", fontsize=None)
    assert b.title.get_fontsize() == a.title.get_fontsize() != 9
    plt.close(fig)


def test_start_end_goal_marker_and_trajectory_style_kept():
    fig, ax = plt.subplots()
    style = {"ls": "-", "color": "black", "label": "true path"}
    plots.trajectories(ax, np.array([[0.0, 0.0], [1.0, 2.0]]), [("est", np.array([[0.0, 0.0], [1.0, 1.0]]),
                                                                  {"ls": "--"})], truth_style=style)
    assert style["label"] == "true path"  # the caller's style is not changed
    plots.start_end(ax, (0, 0), (3, 1), end_marker="*", end_ms=13, edge="black", labels=("start", "goal"))
    lines = ax.get_lines()
    assert [ln.get_label() for ln in lines] == ["true path", "est", "start", "goal"]
    assert lines[3].get_marker() == "*" and lines[3].get_markersize() == 13 and lines[2].get_markersize() == 8
    assert lines[3].get_markeredgecolor() == "black"
    plt.close(fig)


def test_panel_grid_sizes_blank_cells_and_layout():
    fig, axes = plots.panel_grid(5, 3, (2.0, 1.5), extra_height=0.5, layout="constrained")
    assert len(axes) == 5 and tuple(fig.get_size_inches()) == (6.0, 3.5)
    assert [ax.axison for ax in fig.axes] == [True] * 5 + [False]
    assert fig.get_layout_engine() is not None
    plt.close(fig)
    fig, axes = plots.panel_grid(2, 4, (5.0, 4.0))
    assert len(fig.axes) == 2 and tuple(fig.get_size_inches()) == (10.0, 4.0) and fig.get_layout_engine() is None
    plt.close(fig)


def test_outline_traces_the_mask_boundary_and_shifts_it():
    mask = np.zeros((20, 30), bool)
    mask[5:15, 10:20] = True
    fig, (a, b) = plt.subplots(1, 2)
    plots.outline(a, mask, "cyan")
    plots.outline(b, mask, "yellow", lw=0.6, ls="dashed", x_offset=30)
    pa = np.vstack([p.vertices for p in a.collections[-1].get_paths()])
    pb = np.vstack([p.vertices for p in b.collections[-1].get_paths()])
    # The 0.5 level lies half a pixel outside the true cells, on every side.
    assert pa[:, 0].min() == 9.5 and pa[:, 0].max() == 19.5 and pa[:, 1].min() == 4.5 and pa[:, 1].max() == 14.5
    np.testing.assert_allclose(pb, pa + [30.0, 0.0])
    assert b.collections[-1].get_linestyle() != a.collections[-1].get_linestyle()
    plt.close(fig)
