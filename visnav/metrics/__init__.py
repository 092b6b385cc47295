"""Scores against truth: masks (SAD, IoU, F1, Q), matches, trajectories and maps."""

from visnav.metrics.masks import *  # noqa: F401,F403
from visnav.metrics.matches import *  # noqa: F401,F403
from visnav.metrics.trajectory import *  # noqa: F401,F403
