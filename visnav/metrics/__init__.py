"""Scores against truth: masks (SAD, IoU, F1, Q), matches, trajectories and maps."""
