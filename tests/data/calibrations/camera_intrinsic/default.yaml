# The simulator's default camera (fepilot.rover.camera.CameraCalibration.default():
# 640 x 480, f = 310 px, 0.10 m high, pitched 20 deg down), written the way
# Duckietown stores a robot's calibration (ROS camera_info, PyYAML block style).
camera_matrix:
  cols: 3
  data:
  - 310.0
  - 0.0
  - 320.0
  - 0.0
  - 310.0
  - 240.0
  - 0.0
  - 0.0
  - 1.0
  rows: 3
camera_name: default
distortion_coefficients:
  cols: 5
  data:
  - -0.18
  - 0.03
  - 0.0
  - 0.0
  - 0.0
  rows: 1
distortion_model: plumb_bob
image_height: 480
image_width: 640
projection_matrix:
  cols: 4
  data:
  - 310.0
  - 0.0
  - 320.0
  - 0.0
  - 0.0
  - 310.0
  - 240.0
  - 0.0
  - 0.0
  - 0.0
  - 1.0
  - 0.0
  rows: 3
rectification_matrix:
  cols: 3
  data:
  - 1.0
  - 0.0
  - 0.0
  - 0.0
  - 1.0
  - 0.0
  - 0.0
  - 0.0
  - 1.0
  rows: 3
