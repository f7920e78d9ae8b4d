# The simulator's default camera (fepilot.rover.camera.CameraCalibration.default():
# 640 x 480, f = 310 px, 0.10 m high, pitched 20 deg down), written the way
# Duckietown stores a robot's calibration (PyYAML block style).
homography:
- -1.1673011366770437e-19
- -0.00026423826948036595
- -0.24245991221164176
- 0.00083682019181976
- -0.0
- -0.26778246138232326
- 2.490790941015522e-19
- -0.007863537591776769
- 1.0
