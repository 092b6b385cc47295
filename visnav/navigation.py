"""Navigation on a robot's own path masks: map, cost, plan, steer, check the odometry.

A robot that sees the path ahead as a mask (thesis 4.1.3) and knows roughly how it moved
(4.3) builds a top-down cost map of the path at its estimated pose (4.5.2), plans over
that map with D* Lite (4.6) and steers toward the plan. This module holds the pieces
that do not depend on where the frames come from (the synthetic world of
:mod:`visnav.experiments.closed_loop`, or a recorded drive for ``visnav navigate``):

- :class:`LoopConfig`, the settings;
- :class:`PlanningGrid`, the planner's costs fed from the growing view map: a seen cell
  costs by its path belief, shrunk toward one half by how little it has been seen (a
  cell seen once, or only from far away, is not trusted as much as one seen well), plus
  an inflation that keeps the plan away from ground that may not be path, the more so
  the surer the map is that it is not;
- :class:`Navigator`, the map and the planner together, with the odometry check against
  the map (:meth:`Navigator.align_heading`) and the recovery behaviour (stop and turn in
  place to look again where the plan would cross ground the map calls non-path);
- :func:`gate_odometry`, the check of the camera's motion against the commanded one.

Frames of reference: the estimate, the map and the plan live in the *start frame* (x
forward, y left of the start pose), metres and radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from visnav import planning, se2
from visnav._arrays import unique_sorted
from visnav._checks import check_int, check_positive
from visnav.mapping import ViewMap, WorldGrid, range_weight

__all__ = [
    "LoopConfig",
    "PlanningGrid",
    "Navigator",
    "arc",
    "command_toward",
    "gate_odometry",
    "believes_arrived",
]

@dataclass(frozen=True)
class LoopConfig:
    """Settings of one closed-loop run (lengths in metres, angles in degrees).

    Attributes
    ----------
    goal_distance_m : float
        Arc length along the path from the start to the goal.
    start_m : float
        Arc length of the start pose along the path's centre line.
    step_m : float
        Distance commanded per step.
    max_turn_deg : float
        Largest heading change commanded per step (the odometry searches +-8 deg).
    lookahead_m : float
        The robot heads for the plan's point this far ahead.
    plan_m_per_cell : float
        Resolution of the planning grid.
    margin_m : float
        Planning grid margin around the start-goal box.
    unknown_cost, path_gain, block_below : float
        Unseen cells cost ``unknown_cost``; a seen cell with path belief p (mean of the
        masks that covered it) costs ``1 + path_gain (1 - p)``, and is blocked when p is
        below ``block_below`` (0: never; a drifting map with hard walls can shut the goal
        off, so by default seen verge is only expensive).
    clearance_m : float
        A seen cell's path belief is the least of the seen cells within this radius, so
        the plan keeps this far from the verge and from obstacles (0: the cell's own).
    goal_tol_m : float
        Success radius around the goal (true position).
    off_path_limit : int
        Consecutive steps off the true path that count as leaving it.
    max_steps_factor : float
        Steps allowed: this times ``goal_distance_m / step_m``.
    noise_forward, noise_lateral_m, noise_turn_deg : float
        Motion noise: relative std of the distance, std sideways slip (m), std of the
        heading change (deg), per step.
    time_of_day : float
        Hours (lighting and shadow direction).
    weather : str
    odometry_space : {"gray", "invariant"}
        Image the block matcher works on (both pipelines use the same).
    gate_m, gate_deg : float
        The camera's motion estimate is used when it agrees with the commanded motion
        within these bounds (translation, heading); otherwise, or when the camera gives no
        estimate, the robot dead-reckons its command.
    prior_weight : float
        Pseudo-observations of belief one half in every seen cell: a cell's belief is
        ``(sum + prior_weight / 2) / (count + prior_weight)``, so ground seen once, or only
        from far away (see ``range_weight_m``), costs more than ground seen well (0: the
        plain mean).
    doubt_k : float
        A seen cell's belief is lowered by this many standard deviations of its
        observations: ground the views disagree on (a puddle some frames call path and
        some not, the flickering edge of an obstacle) costs more than ground they agree
        on (0: the mean alone).
    range_weight_m : float
        Each pixel's observation counts ``1 / (1 + (d / range_weight_m)^2)`` for ground
        ``d`` metres away (:func:`visnav.mapping.range_weight`), so near views outvote far
        ones (0: every pixel counts one).
    inflation_m, inflation_gain : float
        A seen cell within ``inflation_m`` of a seen cell of belief q costs up to
        ``inflation_gain * (1 - q) * (1 - distance / inflation_m)`` more (the largest over
        those cells): the plan keeps away from ground the map thinks may not be path,
        further the surer the map is (0: no inflation).
    align_deg, align_step_deg, align_margin : float
        The odometry check against the map: the estimated heading is replaced by the one
        within ``+-align_deg`` (every ``align_step_deg``) at which the frame best agrees
        with the map, when that agreement is better by at least the share
        ``align_margin`` (0: no check).
    recovery_below : float
        Recovery: when the plan's next ``recovery_ahead_m`` (or the robot's own cell)
        crosses seen ground of belief below this, the robot stops and turns in place to
        look again, then replans (0: never).
    recovery_ahead_m : float
        How far along the plan that is checked (the camera sees the ground from about a
        metre ahead, so this must reach past that).
    recovery_turns : int
        Turns in place of one recovery before the robot drives on whatever it sees.
    """

    goal_distance_m: float = 15.0
    start_m: float = 2.0
    step_m: float = 0.2
    max_turn_deg: float = 6.0
    lookahead_m: float = 1.2
    plan_m_per_cell: float = 0.1
    margin_m: float = 5.0
    unknown_cost: float = 6.0
    path_gain: float = 12.0
    block_below: float = 0.0
    clearance_m: float = 0.0
    goal_tol_m: float = 0.75
    off_path_limit: int = 3
    max_steps_factor: float = 2.0
    noise_forward: float = 0.05
    noise_lateral_m: float = 0.01
    noise_turn_deg: float = 0.5
    time_of_day: float = 10.0
    weather: str = "clear"
    odometry_space: str = "gray"
    gate_m: float = 0.08
    gate_deg: float = 1.5
    prior_weight: float = 0.0
    doubt_k: float = 0.0
    range_weight_m: float = 0.0
    inflation_m: float = 0.0
    inflation_gain: float = 6.0
    align_deg: float = 0.0
    align_step_deg: float = 0.5
    align_margin: float = 0.05
    recovery_below: float = 0.3
    recovery_turns: int = 3
    recovery_ahead_m: float = 2.0

    def __post_init__(self) -> None:
        if self.odometry_space not in ("gray", "invariant"):
            raise ValueError(f"odometry_space must be 'gray' or 'invariant', got {self.odometry_space!r}")
        for name in ("goal_distance_m", "step_m", "max_turn_deg", "lookahead_m", "plan_m_per_cell",
                     "unknown_cost", "goal_tol_m", "max_steps_factor"):
            check_positive(getattr(self, name), name)
        for name in ("margin_m", "path_gain", "block_below", "clearance_m", "noise_forward", "noise_lateral_m",
                     "noise_turn_deg", "start_m", "prior_weight", "doubt_k", "range_weight_m", "inflation_m", "inflation_gain",
                     "align_deg", "align_margin", "recovery_below"):
            check_positive(getattr(self, name), name, allow_zero=True)
        check_positive(self.align_step_deg, "align_step_deg")
        check_positive(self.recovery_ahead_m, "recovery_ahead_m")
        check_int(self.off_path_limit, "off_path_limit", minimum=1)
        check_int(self.recovery_turns, "recovery_turns", minimum=1)


class PlanningGrid:
    """The planner's costs on a fixed :class:`visnav.mapping.WorldGrid` in the start frame,
    fed from the growing view map.

    The grid keeps, per cell, the cost the map implies (``base``) and the cost the
    planner was last told (``cost``: ``base`` with the robot's 3 x 3 block and the goal
    cell never dearer than an unseen cell). :meth:`refresh` re-reads only the cells a
    frame touched (the view map's dirty rectangle) plus the clamped cells, and returns
    only the cells whose cost changed, so a step's cost does not grow with the map.
    """

    def __init__(self, start_xy: np.ndarray, goal_xy: np.ndarray, cfg: LoopConfig):
        lo = np.minimum(start_xy, goal_xy) - cfg.margin_m
        hi = np.maximum(start_xy, goal_xy) + cfg.margin_m
        self.grid = WorldGrid((lo[0], hi[0], lo[1], hi[1]), cfg.plan_m_per_cell)
        self.cfg = cfg
        self.base = np.full(self.grid.shape, cfg.unknown_cost)
        self.cost = self.base.copy()
        self._clamped = np.zeros((0, 2), np.int64)
        self._stale = np.zeros(0, np.int64)  # cells (flat) a growth re-costed, for the next refresh
        clear = int(round(cfg.clearance_m / cfg.plan_m_per_cell))
        self._infl_cells = int(round(cfg.inflation_m / cfg.plan_m_per_cell)) if cfg.inflation_gain > 0 else 0
        # How far a cell's cost reaches: the map is read this far around every block.
        self._clear_cells = max(clear, self._infl_cells)
        self._clear_disc = clear
        self._disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * clear + 1, 2 * clear + 1))
        self._rings = [cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * k + 1, 2 * k + 1))
                       for k in range(1, self._infl_cells + 1)]

    def _map_costs(self, vm: ViewMap, rows: slice, cols: slice) -> np.ndarray:
        """Costs the map implies for a block of cells (the rule of :class:`LoopConfig`).

        A seen cell is costed by the least path belief of the seen cells within
        ``clearance_m`` (so the plan keeps the robot's half width off the verge and off
        obstacles); the block is read with that margin so its edge cells are exact.
        """
        cfg, r = self.cfg, self._clear_cells
        (r0, r1, _), (c0, c1, _) = rows.indices(self.grid.shape[0]), cols.indices(self.grid.shape[1])
        a0, a1 = max(r0 - r, 0), min(r1 + r, self.grid.shape[0])
        b0, b1 = max(c0 - r, 0), min(c1 + r, self.grid.shape[1])
        p, count = self.grid.resample_counts(vm, slice(a0, a1), slice(b0, b1))
        seen = count > 0
        if cfg.doubt_k > 0:  # views that disagree lower the belief
            p = p - np.float32(cfg.doubt_k) * self.grid.resample_spread(vm, slice(a0, a1), slice(b0, b1))
            np.clip(p, 0, 1, out=p)
        if cfg.prior_weight > 0:  # shrink toward one half by how little a cell was seen
            a = np.float32(cfg.prior_weight)
            p = (p * count + a / 2) / (count + a)
        p = np.where(seen, p, np.float32(1.0))  # unseen cells do not narrow the clearance
        risk = None
        if self._infl_cells:
            # The most any seen cell within reach adds, falling off linearly with distance.
            doubt = np.float32(1.0) - p
            risk = doubt.copy()
            for k, ring in enumerate(self._rings, start=1):
                near = cv2.dilate(doubt, ring, borderType=cv2.BORDER_REPLICATE)
                np.maximum(risk, near * np.float32(1.0 - k / (self._infl_cells + 1)), out=risk)
        if self._clear_disc:
            p = cv2.erode(p, self._disc, borderType=cv2.BORDER_REPLICATE)
        inner = (slice(r0 - a0, r1 - a0), slice(c0 - b0, c1 - b0))
        p, seen = p[inner], seen[inner]
        out = np.full(p.shape, cfg.unknown_cost)
        q = p[seen].astype(np.float64)
        out[seen] = np.where(q < cfg.block_below, np.inf, 1.0 + cfg.path_gain * (1.0 - q))
        if risk is not None:
            out[seen] += cfg.inflation_gain * risk[inner][seen].astype(np.float64)
        return out

    def costs_from(self, vm: ViewMap) -> np.ndarray:
        """The map's costs for the whole grid, rebuilt from scratch (the reference for
        :meth:`refresh`; O(grid size))."""
        if vm.frames == 0:
            return np.full(self.grid.shape, self.cfg.unknown_cost)
        return self._map_costs(vm, slice(0, self.grid.shape[0]), slice(0, self.grid.shape[1]))

    def _clamp_cells(self, here: tuple[int, int], goal: tuple[int, int]) -> np.ndarray:
        r0, c0 = here
        rr, cc = np.mgrid[max(r0 - 1, 0):min(r0 + 2, self.grid.shape[0]), max(c0 - 1, 0):min(c0 + 2, self.grid.shape[1])]
        return np.concatenate([np.stack([rr.ravel(), cc.ravel()], axis=1), np.array([goal])])

    def refresh(self, vm: ViewMap, here: tuple[int, int], goal: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        """Fold the view map's last frame in; returns the changed cells (K, 2) and their costs (K,).

        The robot stands on its own cell, so its 3 x 3 block (and the goal cell) is never
        dearer than an unseen cell: the planner must be able to leave it.
        """
        if vm.frames and vm.dirty_m is not None:
            rows, cols = self.grid.cells_in(vm.dirty_m)
            if rows.stop > rows.start and cols.stop > cols.start:
                r, (h, w) = self._clear_cells, self.grid.shape  # and the cells whose clearance changed
                rows = slice(max(rows.start - r, 0), min(rows.stop + r, h))
                cols = slice(max(cols.start - r, 0), min(cols.stop + r, w))
                self.base[rows, cols] = self._map_costs(vm, rows, cols)
        else:
            rows = cols = slice(0, 0)
        clamp = self._clamp_cells(here, goal)
        w = self.grid.shape[1]
        region = (np.arange(rows.start, rows.stop)[:, None] * w + np.arange(cols.start, cols.stop)[None, :]).ravel()
        ckey = clamp[:, 0] * w + clamp[:, 1]
        touched = unique_sorted(np.concatenate([region, self._clamped[:, 0] * w + self._clamped[:, 1], ckey,
                                                self._stale]))
        self._stale = np.zeros(0, np.int64)
        new = self.base.reshape(-1)[touched]
        new = np.where(np.isin(touched, ckey), np.minimum(new, self.cfg.unknown_cost), new)
        self._clamped = clamp
        flat = self.cost.reshape(-1)
        diff = new != flat[touched]
        keys, costs = touched[diff], new[diff]
        flat[keys] = costs
        return np.stack(np.divmod(keys, w), axis=1), costs

    def grow_to_hold(self, vm: ViewMap, xy: np.ndarray, margin_m: float, step_m: float = 0.0
                     ) -> tuple[int, int, int, int]:
        """Grow the grid (no rebuild) so the points ``xy`` lie ``margin_m`` inside it.

        Returns the rows and columns added (top, bottom, left, right; all zero when none
        were needed, see :meth:`visnav.mapping.WorldGrid.growth_to_hold`). Old cells keep
        their costs and move by (top, left); the new cells take the map's costs. Pass the
        same counts and :attr:`cost` to :meth:`visnav.planning.DStarLite.grow` (and shift
        any cell kept, such as the goal's), and after the next :meth:`refresh` the
        planner plans as on a grid built at the grown extent from the start. (With a
        clearance, the old cells within it of a grown side see map cells beyond the old
        edge now: they are re-costed here and reported by that refresh.)
        """
        counts = self.grid.growth_to_hold(xy, margin_m, step_m)
        if not any(counts):
            return counts
        top, bottom, left, right = counts
        old_h, old_w = self.grid.shape
        self.grid = self.grid.grown(*counts)
        fill = ((top, bottom), (left, right))
        self.base = np.pad(self.base, fill, constant_values=self.cfg.unknown_cost)
        self.cost = np.pad(self.cost, fill, constant_values=self.cfg.unknown_cost)
        self._clamped = self._clamped + np.array([top, left])
        if vm.frames:  # the new strips, as far as the map reaches (beyond it all is unseen)
            h, w, r = *self.grid.shape, self._clear_cells
            mr, mc = self.grid.cells_in(vm.bounds_m)
            old = np.zeros((h, w), bool)
            old[top : top + old_h, left : left + old_w] = True
            # each grown side's strip, and the old cells within the clearance of it
            strips = [(0, top + r, 0, w, top), (top + old_h - r, h, 0, w, bottom),
                      (0, h, 0, left + r, left), (0, h, left + old_w - r, w, right)]
            stale = []
            for r0, r1, c0, c1, grew in strips:
                rows = slice(max(r0, mr.start, 0), min(r1, mr.stop))
                cols = slice(max(c0, mc.start, 0), min(c1, mc.stop))
                if not grew or rows.stop <= rows.start or cols.stop <= cols.start:
                    continue
                costs = self._map_costs(vm, rows, cols)
                self.base[rows, cols] = costs
                keep = old[rows, cols]
                self.cost[rows, cols] = np.where(keep, self.cost[rows, cols], costs)
                rr, cc = np.nonzero(keep)
                stale.append((rr + rows.start) * w + cc + cols.start)
            pending = np.divmod(self._stale, old_w)  # cells still owed to a refresh, moved
            self._stale = np.concatenate([(pending[0] + top) * w + pending[1] + left, *stale])
        return counts


def command_toward(path_xy: np.ndarray, pose: np.ndarray, cfg: LoopConfig) -> tuple[float, float]:
    """(distance, heading change) toward the plan point ``lookahead_m`` ahead."""
    d = np.hypot(path_xy[:, 0] - pose[0], path_xy[:, 1] - pose[1])
    ahead = np.nonzero(d >= cfg.lookahead_m)[0]
    target = path_xy[ahead[0]] if len(ahead) else path_xy[-1]
    bearing = math.atan2(target[1] - pose[1], target[0] - pose[0])
    turn = float(se2.wrap_angle(bearing - pose[2]))
    lim = math.radians(cfg.max_turn_deg)
    turn = max(-lim, min(lim, turn))
    # Slow down for sharp turns so the camera keeps seeing the path.
    dist = cfg.step_m * (0.5 if abs(turn) >= lim else 1.0)
    return dist, turn


def arc(dist: float, turn: float) -> np.ndarray:
    """SE(2) increment of driving ``dist`` while turning by ``turn`` (constant curvature)."""
    return np.array([dist * math.cos(turn / 2), dist * math.sin(turn / 2), turn])


class Navigator:
    """The robot's map and planner: the view map grown from each mask at the estimated
    pose, the planning grid fed from it, and D* Lite replanned from the robot's cell;
    with the odometry check against the map and the recovery behaviour.

    Parameters
    ----------
    camera : visnav.geometry.Camera
    goal_xy : (2,) float
        The goal in the start frame, metres.
    cfg : LoopConfig

    Attributes
    ----------
    view_map : visnav.mapping.ViewMap
        The cost map of path belief (mean of the observations, weighted by range).
    recoveries, recovery_steps : int
        Recoveries begun, and the steps spent turning in place in them.
    heading_fixes : int
        Steps at which :meth:`align_heading` replaced the estimated heading.
    """

    def __init__(self, camera, goal_xy: np.ndarray, cfg: LoopConfig):
        self.cfg = cfg
        self.view_map = ViewMap(camera, m_per_cell=cfg.plan_m_per_cell / 2, kind="cost")
        self.costs = PlanningGrid(np.zeros(2), goal_xy, cfg)
        self.goal_cell = self.costs.grid.cell(goal_xy)
        self.planner = planning.DStarLite(planning.Grid(self.costs.cost.copy()),
                                          self.costs.grid.cell(np.zeros(2)), self.goal_cell)
        # The controller needs the plan only as far as its lookahead point (and a margin).
        self.horizon = int(math.ceil(3 * cfg.lookahead_m / cfg.plan_m_per_cell)) + 4
        self.weight = range_weight(camera, cfg.range_weight_m) if cfg.range_weight_m > 0 else None
        self.recoveries = 0
        self.recovery_steps = 0
        self.heading_fixes = 0
        self._turned = 0  # turns of the current recovery
        self._cooldown = 0  # steps before another recovery may begin

    def replan(self, observation: np.ndarray, est_pose: np.ndarray) -> planning.PlanResult:
        """Paint ``observation`` (path belief per pixel, in [0, 1]) into the map at ``est_pose``,
        pass the changed costs to the planner and plan from the robot's cell (as far as
        :attr:`horizon`)."""
        self.view_map.add(observation.astype(np.float32), est_pose, self.weight)
        here = self.costs.grid.cell(est_pose[:2])
        changed, costs = self.costs.refresh(self.view_map, here, self.goal_cell)
        if len(changed):
            self.planner.update_cells(changed, costs)
        self.planner.move_start(here)
        return self.planner.plan(max_cells=self.horizon)

    def align_heading(self, observation: np.ndarray, est_pose: np.ndarray) -> np.ndarray:
        """The pose with the heading at which ``observation`` best agrees with the map.

        Headings ``est_pose[2] + k * align_step_deg`` within ``+-align_deg`` are tried
        (:meth:`visnav.mapping.ViewMap.disagreement`); the best replaces the estimate only
        when its disagreement is below the estimate's by the share ``align_margin`` and
        both compare at least a square metre of ground. The path's edges fix the
        heading well even where the ground along the path does not fix the position,
        so this catches a rotation error of the odometry before it bends the map.
        """
        cfg = self.cfg
        if cfg.align_deg <= 0 or self.view_map.frames == 0:
            return est_pose
        k = int(math.floor(cfg.align_deg / cfg.align_step_deg + 1e-9))
        offsets = np.radians(cfg.align_step_deg) * np.arange(-k, k + 1)
        poses = np.repeat(np.asarray(est_pose, float)[None], len(offsets), axis=0)
        poses[:, 2] += offsets
        err, cells = self.view_map.disagreement(observation.astype(np.float32), poses)
        enough = cells * self.view_map.m_per_cell**2 >= 1.0
        if not enough[k] or not np.isfinite(err[k]):
            return est_pose
        err = np.where(enough & np.isfinite(err), err, np.inf)
        best = int(np.argmin(err))
        if best == k or err[best] > err[k] * (1.0 - cfg.align_margin):
            return est_pose
        self.heading_fixes += 1
        return poses[best]

    def _doubtful_ahead(self, plan: planning.PlanResult, est_pose: np.ndarray) -> bool:
        """Whether the plan's next ``recovery_ahead_m`` (or the robot's own spot) lies on
        seen ground of belief below ``recovery_below``."""
        cfg = self.cfg
        xy = self.costs.grid.xy(plan.path)
        d = np.hypot(xy[:, 0] - est_pose[0], xy[:, 1] - est_pose[1])
        ahead = xy[(d <= cfg.recovery_ahead_m) & (d >= 2 * cfg.plan_m_per_cell)]
        pts = np.vstack([np.asarray(est_pose[:2], float)[None], ahead])
        p, count = self.view_map.sample_counts(pts)
        if cfg.doubt_k > 0:
            p = np.clip(p - cfg.doubt_k * self.view_map.sample_spread(pts), 0, 1)
        if cfg.prior_weight > 0:
            p = (p * count + cfg.prior_weight / 2) / (count + cfg.prior_weight)
        return bool(np.any((count > 0) & (p < cfg.recovery_below)))

    def command(self, plan: planning.PlanResult, est_pose: np.ndarray) -> tuple[float, float]:
        """(distance, heading change) toward the plan's point ``lookahead_m`` ahead, or a
        turn in place (distance 0) while recovering.

        A recovery begins when the plan's next ``recovery_ahead_m`` crosses ground the map doubts
        (``recovery_below``): the robot stops and turns toward the plan's point (or, when
        that is nearly straight ahead, by the largest turn, to the left on odd and the
        right on even recoveries) so that the next frames look again, from nearer, at what
        it is about to drive on, and the plan is made again on what they show. After
        ``recovery_turns`` turns it drives on, and no recovery begins again before it has
        driven ``lookahead_m``.
        """
        cfg = self.cfg
        dist, turn = command_toward(self.costs.grid.xy(plan.path), est_pose, cfg)
        if cfg.recovery_below <= 0:
            return dist, turn
        if self._cooldown > 0:
            self._cooldown -= 1
            return dist, turn
        if not self._doubtful_ahead(plan, est_pose):
            self._turned = 0
            return dist, turn
        if self._turned >= cfg.recovery_turns:
            self._turned = 0
            self._cooldown = int(math.ceil(cfg.lookahead_m / cfg.step_m))
            return dist, turn
        if self._turned == 0:
            self.recoveries += 1
        self._turned += 1
        self.recovery_steps += 1
        lim = math.radians(cfg.max_turn_deg)
        if abs(turn) < lim / 2:
            turn = lim if self.recoveries % 2 else -lim
        return 0.0, turn


def gate_odometry(estimate, command: tuple[float, float], cfg: LoopConfig) -> tuple[np.ndarray, bool]:
    """The motion to use since the previous frame, and whether it is the camera's.

    The camera's estimate (a :class:`visnav.motion.MotionEstimate`) is trusted when it
    agrees with the commanded motion within ``gate_m`` / ``gate_deg``; without one (or
    far from it) the robot dead-reckons its own command (:func:`arc`).
    """
    cmd = arc(*command)
    agree = (estimate is not None and estimate.ok
             and np.hypot(*(estimate.increment[:2] - cmd[:2])) <= cfg.gate_m
             and abs(float(se2.wrap_angle(estimate.dtheta - cmd[2]))) <= math.radians(cfg.gate_deg))
    return (np.asarray(estimate.increment, float) if agree else cmd), bool(agree)


def believes_arrived(plan: planning.PlanResult, est_pose: np.ndarray, goal_xy: np.ndarray,
                      cfg: LoopConfig) -> bool:
    """Whether the robot thinks it is at the goal (the plan is a cell or two, or its
    estimate is within half the goal radius)."""
    return len(plan.path) <= 2 or float(np.hypot(*(est_pose[:2] - goal_xy))) <= cfg.goal_tol_m / 2


