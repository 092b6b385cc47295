"""Thesis 4.5.2: OR-ing frames keeps a permanent obstacle and fills in a moving one."""

from __future__ import annotations

import numpy as np
import pytest

from visnav import geometry
from visnav.experiments import map_obstacles as mo


@pytest.fixture(scope="module")
def run():
    return mo.obstacle_drive(n_frames=30)


def test_frame_mask_leaves_out_the_disc():
    cam = geometry.default_camera()
    free = mo.frame_mask(cam, (0.0, 0.0, 0.0), np.zeros((0, 3)))
    blocked = mo.frame_mask(cam, (0.0, 0.0, 0.0), [(2.0, 0.0, 0.3)])
    assert free.sum() > blocked.sum() > 0
    uv = geometry.ground_to_image(cam, [2.0, 0.0])
    assert free[int(uv[1]), int(uv[0])] and not blocked[int(uv[1]), int(uv[0])]
    assert not free[0].any()  # above the horizon is not path


def test_or_keeps_the_permanent_obstacle_and_fills_the_moving_one(run):
    t = mo.obstacle_table(run).set_index(["map", "obstacle"])
    assert t.loc[("binary (OR)", "permanent"), "cells"] > 50
    assert t.loc[("binary (OR)", "moving"), "cells"] > 50
    assert t.loc[("binary (OR)", "permanent"), "marked_share"] >= mo.HOLDS_PERMANENT
    assert t.loc[("binary (OR)", "moving"), "marked_share"] <= mo.HOLDS_MOVING
    figs = mo.obstacle_figures(t.reset_index())
    assert "claim holds" in mo.obstacle_paragraph(figs)


def test_an_obstacle_that_stops_in_view_is_kept():
    # The "moving" obstacle does not move: OR must keep it like the permanent one.
    run = mo.obstacle_drive(n_frames=30, moving_start=(5.0, -1.0), moving_step=(0.0, 0.0))
    t = mo.obstacle_table(run).set_index(["map", "obstacle"])
    assert t.loc[("binary (OR)", "moving"), "marked_share"] >= mo.HOLDS_PERMANENT
    text = mo.obstacle_paragraph(mo.obstacle_figures(t.reset_index()))
    assert "holds only in part" in text and "left marked" in text


def test_bad_input():
    with pytest.raises(ValueError, match="n_frames must be at least 2"):
        mo.obstacle_drive(n_frames=1)
    with pytest.raises(ValueError, match="must be positive"):
        mo.obstacle_drive(step_m=0.0)
