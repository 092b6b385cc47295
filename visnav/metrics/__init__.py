"""Scores against truth: masks (SAD, IoU, F1, Q), matches, trajectories and maps."""

from visnav.metrics.masks import (
    Confusion,
    sad,
    confusion,
    iou,
    precision,
    recall,
    f1,
    quality,
    mask_scores,
)
from visnav.metrics.matches import (
    MatchScore,
    match_precision,
    match_score,
    repeatability,
)
from visnav.metrics.trajectory import (
    TimedPoses,
    TrajectoryErrors,
    align_se2,
    absolute_trajectory_error,
    relative_pose_error,
    end_point_drift,
    path_length,
    trajectory_errors,
    final_heading_error,
    relative_pose_errors,
    step_lengths,
    KITTI_LENGTHS_M,
    KittiRelativeError,
    kitti_relative_error,
    map_iou,
    associate,
    read_trajectory,
)
from visnav.metrics.stats import (bootstrap_mean_interval, clopper_pearson_interval, proportions_differ, wilson_interval,
                                  paired_bootstrap_interval, binomial_test, sign_test, mcnemar_exact, interval_verdict)
from visnav.metrics import masks, matches, stats, trajectory

__all__ = [*masks.__all__, *matches.__all__, *trajectory.__all__, *stats.__all__]
