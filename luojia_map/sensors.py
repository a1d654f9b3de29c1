"""Facts about the Livox MID-360 that the simulator, readers and estimator share."""

from __future__ import annotations

import numpy as np

#: LiDAR origin in the IMU frame, p_I = R_LI · p_L + t_LI (metres). The MID-360 manual puts the
#: IMU at (11.0, 23.29, -44.12) mm in point-cloud coordinates, hence the negated vector; this
#: is the value FAST-LIO2's mid360 config uses.
MID360_T_LI = np.array([-0.011, -0.02329, 0.04412])
MID360_R_LI = np.eye(3)

MID360_FOV_VERTICAL_DEG = (-7.0, 52.0)
MID360_POINT_RATE = 200_000  # points per second
MID360_FRAME_RATE = 10.0  # Hz
MID360_MIN_RANGE = 0.1  # metres (close-range blind zone of the sensor itself)
MID360_MAX_RANGE = 40.0  # metres at 10 % reflectivity
MID360_IMU_RATE = 200.0  # Hz
#: Full scale of the MID-360's IMU (TDK ICM-40609) at its widest setting: no reading of it
#: can exceed ±32 g or ±2000 °/s per axis, so one beyond is a corrupt sample, not motion.
MID360_IMU_ACCEL_RANGE = 32.0 * 9.80665  # m/s²
MID360_IMU_GYRO_RANGE = float(np.radians(2000.0))  # rad/s
#: No LiDAR these readers serve returns a point this far (the MID-360: 70 m at 80 %
#: reflectivity; long-range Livox units: 500 m): one beyond is a corrupt value.
MAX_POINT_RANGE = 1000.0  # metres
#: A sweep lasts 0.1 s at the MID-360's 10 Hz (0.2 s at the slowest rate a driver offers);
#: a point timed later than this after its scan's stamp is corrupt. The readers' unit
#: detection assumes the same bound (io.codec: one scan lasts at most 1.5 s).
MAX_SWEEP_S = 1.5

LIDAR_TOPIC = "/livox/lidar"
IMU_TOPIC = "/livox/imu"
