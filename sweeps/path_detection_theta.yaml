# The thesis path detector (4.1.3) over the log-chromaticity angle and the band width,
# scored by mean IoU on the bundled frames with a path truth (CamVid, KITTI road, DIPLODOC).
#   visnav sweep visnav.experiments.sweeps:path_detection_point sweeps/path_detection_theta.yaml
parameters:
  theta_deg: [0, 15, 30, 43.58, 45, 60, 75, 90, 105, 120, 135, 150, 165, 180]
  k: [1.5, 2.0, 2.5, 3.0, 4.0, 5.0]
