"""LiDAR-inertial odometry: the error-state iterated Kalman filter of FAST-LIO2.

The filter's algebra is numpy; its per-point kernels (propagation, deskew, plane fits, the
normal equations) are the compiled core's (:mod:`luojia_map.native`).

- :mod:`.state`: the state on SO(3) × R¹⁵ and ⊞/⊟;
- :mod:`.ieskf`: IMU propagation (F_x, F_w Q F_wᵀ) and the iterated update with the
  state-dimension gain (LUOJIA Explorer paper Eq. 1);
- :mod:`.scan`: preprocessing and backward-propagation undistortion;
- :mod:`.matching`: point-to-plane residuals against the thinned map;
- :mod:`.init`: rest initialisation (gravity, biases, units);
- :mod:`.imu_buffer`: the IMU samples not yet consumed, their gaps and silences;
- :mod:`.predictor`: the motion prior, chosen once (IMU propagation or constant velocity);
- :mod:`.fit`: one scan registered under one hypothesis (predict, deskew, downsample, match);
- :mod:`.diagnostics`: the run's problem counts and warning texts;
- :mod:`.odometry`: the streaming engine used by :mod:`luojia_map.pipeline`.
"""

from luojia_map.lio.ieskf import ImuNoise, iterated_update, measurement_gain, propagate, state_gain
from luojia_map.lio.odometry import LioOdometry, ScanResult
from luojia_map.lio.state import NavState, boxminus, boxplus

__all__ = [
    "ImuNoise",
    "LioOdometry",
    "NavState",
    "ScanResult",
    "boxminus",
    "boxplus",
    "iterated_update",
    "measurement_gain",
    "propagate",
    "state_gain",
]
