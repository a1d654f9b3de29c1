"""Simulator outputs on disk: recording round trip, GT TUM, scene PLY, overwrite rules, CLI."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import open3d as o3d
import pytest

from luojia_cli.main import run
from luojia_map.errors import InputError, OutputError
from luojia_map.io import open_recording
from luojia_map.sim import sidecar_paths, simulate, simulate_to_file
from luojia_map.types import ImuSample, LidarScan


@pytest.mark.parametrize("suffix", [".bag", ".mcap"])
def test_recording_round_trip(tmp_path: Path, suffix: str) -> None:
    out = tmp_path / f"flight{suffix}"
    paths = simulate_to_file("lab", out, profile="aggressive", duration=2.5, seed=4)
    assert paths == sidecar_paths(out)
    assert paths["ground_truth"].name == "flight.gt.tum"
    assert paths["scene"].name == "flight.scene.ply"
    sim = simulate("lab", "aggressive", duration=2.5, seed=4)
    ref = list(sim.messages())
    with open_recording(out) as rec:
        got = list(rec.messages())
        assert rec.imu_units == "g"  # written as the MID-360 driver does
    assert len(got) == len(ref) == 25 + 501
    for a, b in zip(got, ref, strict=True):
        assert type(a) is type(b)
        if isinstance(b, LidarScan):
            assert np.all(np.any(b.points != 0, axis=1))  # in memory: real returns only
            assert a.t0 == pytest.approx(b.t0, abs=1e-6)
            assert np.array_equal(a.points, b.points)
            # PointCloud2 stores absolute ns as float64, whose spacing at 1.7e18 ns is 256 ns:
            # two such steps (stamp and point) bound the offset error
            assert np.abs(a.offsets - b.offsets).max() <= 512e-9
            assert np.array_equal(a.line, b.line)
            assert np.array_equal(a.intensity, b.intensity)
            assert a.t_end == pytest.approx(b.t_end, abs=512e-9)
        else:
            assert isinstance(a, ImuSample)
            assert a.t == pytest.approx(b.t, abs=1e-6)
            assert np.allclose(a.accel, b.accel, rtol=0, atol=1e-9)
            assert np.allclose(a.gyro, b.gyro, rtol=0, atol=1e-12)


def test_bag_holds_the_drivers_zero_points(tmp_path: Path) -> None:
    """Independent of our reader: rosbags itself sees 20 000 firings per CustomMsg, some zero."""
    from rosbags.rosbag1 import Reader

    from luojia_map.io.msgdefs import ros1_store

    out = tmp_path / "z.bag"
    simulate_to_file("corridor", out, duration=0.6, seed=2)
    store = ros1_store()
    scans = []
    with Reader(out) as bag:
        for conn, _, raw in bag.messages():
            if conn.msgtype.endswith("CustomMsg"):
                scans.append(store.deserialize_ros1(raw, conn.msgtype))
    assert len(scans) == 6
    for msg in scans:
        assert msg.point_num == len(msg.points) == 20_000
        xyz = np.array([[p.x, p.y, p.z] for p in msg.points])
        zeros = np.all(xyz == 0, axis=1)
        assert 0.003 < zeros.mean() < 0.03 and not zeros[-1]
        # ns after timebase; the LidarScan carries float32 offsets (±4 ns at 0.1 s)
        assert abs(msg.points[-1].offset_time - 99_995_000) <= 4
        assert msg.timebase == msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def test_ground_truth_file_and_scene_mesh(tmp_path: Path) -> None:
    out = tmp_path / "cave.bag"
    paths = simulate_to_file("cave", out, profile="gentle", duration=1.5, seed=0)
    sim = simulate("cave", "gentle", duration=1.5, seed=0)
    text = paths["ground_truth"].read_text()
    lines = text.splitlines()
    assert len(lines) == sim.num_imu + sim.num_scans == 301 + 15
    assert lines[0].startswith("1700000000.000000000 0.000000000 0.000000000 0.000000000 ")
    assert lines[1].startswith("1700000000.005000000 ")  # exact ns, not float64 noise
    assert lines[20].startswith("1700000000.099995000 ")  # the first scan's end
    table = np.loadtxt(paths["ground_truth"])
    assert table.shape == (316, 8)
    gt = sim.ground_truth()
    assert np.allclose(table[:, 0], gt.stamps, atol=1e-6)
    assert np.allclose(table[:, 1:4], gt.positions, atol=1e-9)
    assert np.allclose(table[:, 4:], gt.quaternions, atol=1e-11)

    # a real TUM reader (evo) accepts it
    from evo.tools import file_interface

    traj = file_interface.read_tum_trajectory_file(str(paths["ground_truth"]))
    assert traj.num_poses == 316

    mesh = o3d.io.read_triangle_mesh(str(paths["scene"]))
    assert len(mesh.triangles) == len(sim.scene.mesh.triangles)
    assert np.allclose(np.asarray(mesh.vertices), np.asarray(sim.scene.mesh.vertices), atol=1e-6)
    assert mesh.is_watertight()


def test_progress_callback(tmp_path: Path) -> None:
    calls: list[tuple[int, int]] = []
    simulate_to_file(
        "lab", tmp_path / "p.mcap", duration=0.8, progress=lambda d, t, i: calls.append((d, t))
    )
    assert calls == [(k, 8) for k in range(1, 9)]


def test_refuses_to_overwrite(tmp_path: Path) -> None:
    out = tmp_path / "lab.mcap"
    simulate_to_file("lab", out, duration=0.5)
    before = out.read_bytes()
    with pytest.raises(OutputError, match="already exists"):
        simulate_to_file("lab", out, duration=0.5, seed=1)
    assert out.read_bytes() == before
    # only the sidecar existing is enough to refuse
    other = tmp_path / "x.bag"
    sidecar_paths(other)["ground_truth"].write_text("keep me")
    with pytest.raises(OutputError):
        simulate_to_file("lab", other, duration=0.5)
    assert not other.exists()
    simulate_to_file("lab", out, duration=0.5, seed=1, force=True)
    assert out.read_bytes() != before
    with pytest.raises(InputError, match="suffix"):
        simulate_to_file("lab", tmp_path / "lab.txt", duration=0.5)


def test_cli_simulate(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "c.bag"
    assert run(["simulate", "corridor", "--out", str(out), "--duration", "1.2", "--seed", "3"]) == 0
    assert out.exists() and (tmp_path / "c.gt.tum").exists() and (tmp_path / "c.scene.ply").exists()
    with open_recording(out) as rec:
        assert rec.num_scans == 12
    assert run(["simulate", "corridor", "--out", str(out), "--duration", "1.2"]) == 2
    assert run(["simulate", "moon", "--out", str(tmp_path / "m.bag")]) == 2
    err = capsys.readouterr().err
    assert "'moon' is not one of 'lab', 'corridor', 'cave'" in err and "Traceback" not in err
    assert not (tmp_path / "m.bag").exists()
    assert run(["simulate", "lab", "--out", str(tmp_path / "a.mcap"), "--profile", "wild"]) == 2
    assert (
        run(
            [
                "simulate",
                "lab",
                "--out",
                str(out),
                "--duration",
                "0.5",
                "--force",
                "--profile",
                "aggressive",
            ]
        )
        == 0
    )
