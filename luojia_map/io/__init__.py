"""Recording readers and writers: ROS1 bags, ROS2 bags, MCAP and PCD/PLY folders.

One streaming API (:func:`open_recording`) yields LiDAR scans and IMU samples merged in
time order and in SI units, whatever container and message flavour the MID-360 (or another
LiDAR) was recorded with; :func:`write_recording` writes what the MID-360 driver records.
"""

from luojia_map.io.recording import Recording, open_recording
from luojia_map.io.scan_filter import ScanFilter
from luojia_map.io.writer import write_recording

__all__ = ["Recording", "ScanFilter", "open_recording", "write_recording"]
