"""The KISS-SLAM peer against a stand-in package: how it is configured, fed and finished.

KISS-SLAM itself needs numpy < 2.3 (map-closures pins it), so the test venv does not have it;
a stand-in with the same interface checks what luojia does with it.
"""

from __future__ import annotations

import sys
import types
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from luojia_map.errors import InputError
from luojia_map.evaluation.methods import METHODS, KissSlamMethod


class _FakeSlam:
    def __init__(self, cfg: Any) -> None:
        self.cfg = cfg
        self.scans: list[int] = []
        self.finished: list[str] = []
        self.local_map_graph = SimpleNamespace(
            last_local_map=SimpleNamespace(keypose=np.eye(4)),
            erase_last_local_map=lambda: self.finished.append("erase"),
        )
        self.odometry = SimpleNamespace(last_pose=np.eye(4))
        self.drop = 0  # poses the final optimisation leaves out

    def process_scan(self, points: np.ndarray, times: np.ndarray) -> None:
        self.scans.append(len(points))
        self.odometry.last_pose = np.eye(4)
        self.odometry.last_pose[0, 3] = len(self.scans)

    def generate_new_node(self) -> None:
        self.finished.append("node")

    def fine_grained_optimization(self) -> tuple[list[np.ndarray], None]:
        poses = []
        for k in range(len(self.scans) - self.drop):
            T = np.eye(4)
            T[1, 3] = 10.0 + k
            poses.append(T)
        return poses, None


@pytest.fixture
def fake_kiss_slam(monkeypatch: pytest.MonkeyPatch) -> None:
    def section(**kw: Any) -> SimpleNamespace:
        return SimpleNamespace(**kw)

    def load_config(path: Any) -> SimpleNamespace:
        odometry = section(
            preprocessing=section(max_range=100.0, min_range=0.0, deskew=False),
            mapping=section(voxel_size=1.0),
            registration=section(max_num_threads=0),
        )
        return section(odometry=odometry, local_mapper=section(splitting_distance=100.0))

    pkg = types.ModuleType("kiss_slam")
    config = types.ModuleType("kiss_slam.config")
    slam = types.ModuleType("kiss_slam.slam")
    config.load_config = load_config  # type: ignore[attr-defined]
    slam.KissSLAM = _FakeSlam  # type: ignore[attr-defined]
    for name, mod in (("kiss_slam", pkg), ("kiss_slam.config", config), ("kiss_slam.slam", slam)):
        monkeypatch.setitem(sys.modules, name, mod)


def test_kiss_slam_is_configured_fed_and_finished_as_its_pipeline_does(
    fake_kiss_slam: None,
) -> None:
    assert METHODS["kiss-slam"] is KissSlamMethod
    method = KissSlamMethod()
    feed = method._odometry()
    cfg = feed.slam.cfg
    assert cfg.odometry.preprocessing.max_range == 40.0
    assert cfg.odometry.preprocessing.min_range == 0.3 and cfg.odometry.preprocessing.deskew
    assert cfg.odometry.mapping.voxel_size == 0.4
    assert cfg.odometry.registration.max_num_threads == 1
    assert cfg.local_mapper.splitting_distance == 25.0
    live = []
    for n in (5, 6, 7):
        feed.register_frame(np.zeros((n, 3)), np.zeros(n))
        live.append(feed.last_pose.copy())
    assert [T[0, 3] for T in live] == [1.0, 2.0, 3.0]
    final = method._final_poses(feed, live)
    assert feed.slam.finished == ["node", "erase"]
    assert [T[1, 3] for T in final] == [10.0, 11.0, 12.0]  # the optimised poses, not the live


def test_kiss_slam_losing_poses_is_an_input_error(fake_kiss_slam: None) -> None:
    method = KissSlamMethod()
    feed = method._odometry()
    feed.register_frame(np.zeros((5, 3)), np.zeros(5))
    feed.slam.drop = 1
    with pytest.raises(InputError, match="0 poses for 1 scans"):
        method._final_poses(feed, [np.eye(4)])
