"""uavpose: UAV pose estimation from IMU, magnetometer, monocular VO and a range sensor.

Implements Xiong et al. 2017 (see docs/design.md): alignment, ultrasonic scale, 15-state ESKF.
"""

__version__ = "0.1.0"
