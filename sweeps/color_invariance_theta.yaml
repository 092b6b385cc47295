# Experiment 01 (color invariance) at a few projection angles; with --fast each point
# runs the notebook's small setting.
#   visnav sweep 01_color_invariance sweeps/color_invariance_theta.yaml --fast
parameters:
  theta_deg: [30.0, 43.58, 60.0]
