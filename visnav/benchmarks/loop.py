"""Closed-loop benchmarks: the per-step cost of mapping and replanning over a long drive.

A drive of 2,000 steps of 0.2 m (400 m) along a gentle S-bend: at every step the
robot's path mask (a 1.6 m wide band straight ahead, the same every frame, so only the
map's growth varies) is added to a cost view map at the pose, the planning grid (0.1 m
cells) starts as the start-goal box with a 5 m margin and grows without a rebuild
whenever the robot comes within 5 m of its edge, by at least 10 m a side
(:meth:`visnav.experiments.closed_loop.PlanningGrid.grow_to_hold` and
:meth:`visnav.planning.DStarLite.grow`: the S-bend swings some 40 m off the straight
line, so the grid ends about 4 times its first size), takes the cells the frame touched
(:meth:`~visnav.experiments.closed_loop.PlanningGrid.refresh`), D* Lite hears of the
changed cells only, the start moves, and the plan is extracted as far as the controller
looks. Rendering, detection and odometry cost the same at every step and are left out.

- ``loop step`` times one such step at the end of a drive, beside the same step planned
  by A* from scratch on the planning grid (:func:`scratch_copy`; the tests check both
  plan the same cost), and beside the same step with the planning cost rebuilt from the
  whole map and diffed against the planner's
  (:meth:`~visnav.experiments.closed_loop.PlanningGrid.costs_from`, the way the loop
  worked before; the tests check both give the same costs);
- its row also reports the median step (CPU time) of a whole drive's first and last
  100 steps (targets: last under 25 ms and within 10 % of the first), the number of
  steps at which the grid grew and the median CPU time of those steps;
- ``grid grows`` times D* Lite growing a planned 1000x1000 grid by 100 rows beside
  the robot and replanning, beside a planner built afresh on the grown grid.
"""

from __future__ import annotations

import math
import time

import numpy as np

from visnav import geometry, planning
from visnav.bench import Case
from visnav.experiments.closed_loop import LoopConfig, PlanningGrid
from visnav.mapping import ViewMap

__all__ = [
    "GROW_MARGIN_M",
    "GROW_STEP_M",
    "band_mask",
    "s_bend",
    "Drive",
    "copy_rebuilding",
    "scratch_copy",
    "first_and_last",
    "cases",
]


#: The planning grid grows when the robot comes this close to its edge (metres) ...
GROW_MARGIN_M = 5.0
#: ... by at least this much on that side (metres).
GROW_STEP_M = 10.0


def band_mask(camera, half_width_m: float = 0.8) -> np.ndarray:
    """(H, W) bool: the pixels whose ground point lies within ``half_width_m`` of the robot's axis."""
    v, u = np.mgrid[0:camera.height, 0:camera.width]
    g = np.asarray(geometry.image_to_ground(camera, np.c_[u.ravel(), v.ravel()].astype(float),
                                            above_horizon="nan")).reshape(camera.height, camera.width, 2)
    with np.errstate(invalid="ignore"):
        return np.isfinite(g[..., 0]) & (np.abs(g[..., 1]) < half_width_m)


def s_bend(n_steps: int, step_m: float = 0.2) -> np.ndarray:
    """(n_steps + 1, 3) poses along a gentle S-bend starting at the origin heading along x."""
    s = np.arange(n_steps + 1) * step_m
    length = max(s[-1], 1.0)
    heading = 0.35 * np.sin(2 * np.pi * s / length)
    poses = np.zeros((n_steps + 1, 3))
    poses[:, 2] = heading
    poses[1:, 0] = np.cumsum(step_m * np.cos(heading[:-1]))
    poses[1:, 1] = np.cumsum(step_m * np.sin(heading[:-1]))
    return poses


class Drive:
    """The mapping and planning half of the closed loop along :func:`s_bend`.

    ``incremental=False`` rebuilds the planning cost from the whole map every step and
    diffs it against the planner's (the loop's previous way). ``grow=False`` keeps the
    first grid (the robot is then clamped to its edge where the bend leaves it).
    ``from_scratch=True`` plans every step by A* from scratch on the current planning
    grid instead of repairing D* Lite (the mapping is the same): the baseline a user
    without an incremental planner would write.
    """

    def __init__(self, n_steps: int = 2000, step_m: float = 0.2, incremental: bool = True,
                 grow: bool = True, cfg: LoopConfig | None = None) -> None:
        self.camera = geometry.default_camera()
        self.mask = band_mask(self.camera).astype(np.float32)
        self.poses = s_bend(n_steps, step_m)
        self.cfg = cfg or LoopConfig(margin_m=5.0)
        goal = self.poses[-1, :2]
        self.pg = PlanningGrid(np.zeros(2), goal, self.cfg)
        self.goal_cell = self.pg.grid.cell(goal)
        self.vm = ViewMap(self.camera, m_per_cell=self.cfg.plan_m_per_cell / 2, kind="cost")
        self.planner = planning.DStarLite(planning.Grid(self.pg.cost.copy()), self.pg.grid.cell(np.zeros(2)),
                                          self.goal_cell)
        self.horizon = int(math.ceil(3 * self.cfg.lookahead_m / self.cfg.plan_m_per_cell)) + 4
        self.incremental = incremental
        self.grow = grow
        self.from_scratch = False
        self.grew_at: list[int] = []
        self.t = 0

    def step(self) -> planning.PlanResult:
        """Map the next frame and replan; returns the plan (raises at the end of the drive)."""
        pose = self.poses[self.t]
        self.t += 1
        self.vm.add(self.mask, pose)
        if self.grow:
            counts = self.pg.grow_to_hold(self.vm, pose[:2], GROW_MARGIN_M, GROW_STEP_M)
            if any(counts):
                if self.from_scratch:  # the D* Lite is not kept up to date
                    self.goal_cell = (self.goal_cell[0] + counts[0], self.goal_cell[1] + counts[2])
                else:
                    self.planner.grow(*counts, cost=self.pg.cost)
                    self.goal_cell = self.planner.goal
                self.grew_at.append(self.t - 1)
        here = self.pg.grid.cell(pose[:2])
        if self.incremental:
            cells, costs = self.pg.refresh(self.vm, here, self.goal_cell)
        else:
            new = self.pg.costs_from(self.vm)
            r0, c0 = here
            block = new[max(r0 - 1, 0):r0 + 2, max(c0 - 1, 0):c0 + 2]
            np.minimum(block, self.cfg.unknown_cost, out=block)
            new[self.goal_cell] = min(new[self.goal_cell], self.cfg.unknown_cost)
            cells = np.argwhere(new != self.pg.cost)
            costs = new[cells[:, 0], cells[:, 1]]
            self.pg.cost = new
        if self.from_scratch:
            res = planning.astar(planning.Grid(self.pg.cost), here, self.goal_cell)
            return planning.PlanResult(res.path[: self.horizon + 1], res.cost, res.expanded, res.reached,
                                       res.reason, res.algorithm)
        if len(cells):
            self.planner.update_cells(cells, costs)
        self.planner.move_start(here)
        return self.planner.plan(max_cells=self.horizon)

    def run(self, steps: int) -> np.ndarray:
        """Run ``steps`` steps; returns each one's CPU time in milliseconds (CPU, not wall,
        time: other processes on a shared machine do not inflate single steps)."""
        out = np.empty(steps)
        for k in range(steps):
            t0 = time.process_time()
            self.step()
            out[k] = (time.process_time() - t0) * 1e3
        return out


def first_and_last(n_steps: int = 2000, window: int = 100) -> dict[str, float]:
    """Median step time (ms) over the first and the last ``window`` steps of a whole drive,
    and the steps at which the grid grew (count, median ms, final grid cells)."""
    drive = Drive(n_steps)
    ms = drive.run(n_steps)
    first, last = float(np.median(ms[:window])), float(np.median(ms[-window:]))
    grew = ms[drive.grew_at] if drive.grew_at else np.zeros(1)
    return {"first_100_ms": first, "last_100_ms": last, "last_over_first": last / first,
            "grow_steps": float(len(drive.grew_at)), "grow_step_ms": float(np.median(grew)),
            "grid_mcells": drive.pg.grid.shape[0] * drive.pg.grid.shape[1] / 1e6}


class _Grower:
    """Each call takes a fresh copy of a planned D* Lite on a random grid, grows it by
    ``rows`` rows below (beside the robot at the bottom centre) and replans."""

    def __init__(self, n: int, rows: int, copies: int) -> None:
        import copy

        from visnav.benchmarks.planning import random_grid

        cost, start, goal = random_grid((n, n), seed=2)
        extra, _, _ = random_grid((rows, n), seed=3)
        self.grown = np.concatenate([cost, extra])
        self.start, self.goal, self.rows = start, goal, rows
        planner = planning.DStarLite(planning.Grid(cost), start, goal)
        planner.plan()
        self.copies = [copy.deepcopy(planner) for _ in range(copies)]

    def __call__(self) -> planning.PlanResult:
        planner = self.copies.pop()
        planner.grow(bottom=self.rows, cost=self.grown)
        return planner.plan()

    def fresh(self) -> planning.PlanResult:
        return planning.DStarLite(planning.Grid(self.grown), self.start, self.goal).plan()


def copy_rebuilding(drive: Drive) -> Drive:
    """A copy of a drive in its current state that from now on rebuilds the planning cost
    from the whole map every step (``incremental=False``)."""
    import copy

    out = copy.deepcopy(drive)
    out.incremental = False
    return out


def scratch_copy(drive: Drive) -> Drive:
    """A copy of a drive in its current state that from now on plans by A* from scratch."""
    import copy

    out = copy.deepcopy(drive)
    out.from_scratch = True
    return out


def cases(quick: bool = False) -> list[Case]:
    n = 200 if quick else 2000
    ours = Drive(n + 50)
    ours.run(n - 30)  # near the end of the drive: the map and the planning grid are large
    scratch = scratch_copy(ours)  # the same state, from here on replanned from scratch
    full = copy_rebuilding(ours)  # ... or with the cost rebuilt from the whole map
    repeats = 5
    n_grid = 100 if quick else 1000
    grower = _Grower(n_grid, n_grid // 10, repeats)
    return [Case(
        "loop", f"loop step after {n - 30} steps (map + D* Lite; {ours.pg.grid.shape[0]}x{ours.pg.grid.shape[1]} grid)",
        ours.step, scratch.step, "A* from scratch on the planning grid every step", repeats=repeats,
        measure=lambda: first_and_last(n, min(100, n // 4)),
        limits=None if quick else {"last_100_ms": 25.0, "last_over_first": 1.1},
    ), Case(
        "loop", "loop step (as above) vs the planning cost rebuilt from the whole map and diffed",
        ours.step, full.step, "cost rebuilt from the whole map + D* Lite", repeats=repeats,
    ), Case(
        "loop", f"grid grows by {n_grid // 10} rows beside the robot + D* Lite replan, random {n_grid}x{n_grid}",
        grower, grower.fresh, "D* Lite built afresh on the grown grid", repeats=repeats,
    )]
