"""Output safety: one run per folder, no overwrite without --force, failures lose nothing.

"Untouched" is checked byte for byte: the folder's files are read before and after.
"""

from __future__ import annotations

import errno
import shutil
import signal
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

import luojia_map.io as lio_io
from luojia_cli.main import run
from luojia_map.errors import Interrupted, OutputError, RecordingError
from luojia_map.io import write_recording
from luojia_map.pipeline import run_mapping
from luojia_map.types import ImuSample, LidarScan

from support.cli import CliRun, run_cli
from support.map_folder import check_map_folder, leftovers, snapshot

LOCK = ".luojia.lock"


@pytest.fixture(scope="module")
def earlier_run(lab_bag: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished ``luojia map`` folder: the "earlier outputs" a later run must not lose."""
    out = tmp_path_factory.mktemp("earlier") / "run"
    assert run(["map", str(lab_bag), "--out", str(out), "--max-scans", "15"]) == 0
    return out


@pytest.fixture
def earlier(earlier_run: Path, tmp_path: Path) -> tuple[Path, dict[str, bytes]]:
    """A private copy of the earlier outputs and their bytes."""
    out = tmp_path / "run"
    shutil.copytree(earlier_run, out)
    return out, snapshot(out)


def _one_error_line(text: str) -> str:
    lines = [ln for ln in text.splitlines() if ln.strip() and "━" not in ln and "/?" not in ln]
    errors = [ln for ln in lines if ln.startswith("error:")]
    assert len(errors) == 1 and "Traceback" not in text, text
    return errors[0]


# ------------------------------------------------------------------------ one writer


def test_second_run_into_a_busy_folder_is_refused(
    lab_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    with CliRun(["map", str(lab_bag), "--out", str(out), "--max-scans", "150"]) as first:
        first.wait_progress(5)
        pid = int((out / LOCK).read_text())
        # A second run (this process, so it reaches the folder within milliseconds, while
        # the first is surely still working). --force overwrites outputs, never a folder
        # another run is writing.
        capsys.readouterr()
        assert run(["map", str(lab_bag), "--out", str(out), "--force"]) == 2
        line = _one_error_line(capsys.readouterr().err)
        assert "in use by another luojia run" in line and f"pid {pid}" in line, line
        assert pid == first.proc.pid
        assert first.proc.poll() is None, "the first run must still be working"
        assert first.finish(timeout=180) == 0, first.stderr[-2000:]
    rep = check_map_folder(out)  # the first run's outputs, whole and its own
    assert rep["scans"] == 150 and rep["interrupted"] is False


def test_stale_lock_whose_pid_was_reused_is_taken_over(
    lab_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    out.mkdir()
    (out / LOCK).write_text("1")  # left by a run killed before a reboot; pid 1 is init now
    code = run(["map", str(lab_bag), "--out", str(out), "--max-scans", "5"])
    assert code == 0, capsys.readouterr().err
    assert check_map_folder(out)["scans"] == 5


# ------------------------------------------------------------------------ no overwrite


def test_existing_outputs_are_not_overwritten_without_force(
    lab_bag: Path, earlier: tuple[Path, dict[str, bytes]]
) -> None:
    out, before = earlier
    code, proc = run_cli(["map", str(lab_bag), "--out", str(out), "--max-scans", "5"])
    assert code == 2
    msg = proc.messages()
    assert len(msg) == 1 and "already exists; use --force" in msg[0], msg
    assert snapshot(out) == before


@pytest.mark.parametrize("name", ["report.json", "map.ply", "overview.png"])
def test_one_existing_output_is_enough_to_refuse(
    lab_bag: Path, tmp_path: Path, name: str, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    out.mkdir()
    (out / name).write_bytes(b"someone's earlier file")
    assert run(["map", str(lab_bag), "--out", str(out), "--max-scans", "5"]) == 2
    assert "already exists" in _one_error_line(capsys.readouterr().err)
    assert snapshot(out) == {name: b"someone's earlier file"}


def test_other_commands_refuse_to_overwrite(
    earlier: tuple[Path, dict[str, bytes]], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """simulate, evaluate, grid and export refuse an existing target without --force."""
    out, _ = earlier
    targets = {
        "bag": tmp_path / "x.bag",
        "eval": tmp_path / "ev",
        "bt": tmp_path / "x.bt",
        "ply": tmp_path / "x.ply",
    }
    targets["eval"].mkdir()
    (targets["eval"] / "evaluation.json").write_text("{}")
    for k in ("bag", "bt", "ply"):
        targets[k].write_bytes(b"earlier " + k.encode())
    before = {k: snapshot(tmp_path) for k in targets}
    tum = str(out / "trajectory.tum")
    cases = [
        ["simulate", "lab", "--out", str(targets["bag"]), "--duration", "3"],
        ["evaluate", tum, tum, "--out", str(targets["eval"])],
        ["grid", str(out), "--out", str(targets["bt"])],
        ["export", str(out), "--to", str(targets["ply"])],
    ]
    for args in cases:
        assert run(args) == 2, args
        line = _one_error_line(capsys.readouterr().err)
        assert "exist" in line and "--force" in line, (args, line)
    assert snapshot(tmp_path) == before["bag"]


# ------------------------------------------------------------- failures lose nothing


def test_kill_9_mid_run_leaves_earlier_outputs_untouched(
    lab_bag: Path, earlier: tuple[Path, dict[str, bytes]]
) -> None:
    out, before = earlier
    with CliRun(["map", str(lab_bag), "--out", str(out), "--force"]) as proc:
        proc.wait_progress(20)
        proc.interrupt_group(signal.SIGKILL)
        assert proc.finish(timeout=60) == -signal.SIGKILL
    after = snapshot(out)
    assert after.pop(LOCK, None) is not None  # a dead process cannot remove its lock...
    assert after == before
    assert set(leftovers(out)) == {LOCK}
    # ...but the next run sees its owner is gone and takes the folder over.
    assert run(["map", str(lab_bag), "--out", str(out), "--max-scans", "5", "--force"]) == 0
    assert check_map_folder(out)["scans"] == 5


def _garbage_bag(path: Path) -> Path:
    rng = np.random.default_rng(7)
    path.write_bytes(b"#ROSBAG V2.0\n" + rng.integers(0, 256, 200_000, dtype=np.uint8).tobytes())
    return path


def _imu_only_bag(path: Path, lab_bag: Path) -> Path:
    with lio_io.open_recording(lab_bag) as rec:
        imu = [m for m in rec.messages() if isinstance(m, ImuSample)][:1000]
    return write_recording(path, iter(imu))


@pytest.mark.parametrize("case", ["garbage", "imu-only", "wrong-topic", "header-only"])
def test_failed_run_with_force_leaves_earlier_outputs_untouched(
    case: str,
    lab_bag: Path,
    earlier: tuple[Path, dict[str, bytes]],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    out, before = earlier
    extra: list[str] = []
    if case == "garbage":
        bag = _garbage_bag(tmp_path / "garbage.bag")
    elif case == "imu-only":
        bag = _imu_only_bag(tmp_path / "imu.bag", lab_bag)
    elif case == "wrong-topic":
        bag, extra = lab_bag, ["--lidar-topic", "/livox/lidra"]
    else:
        bag = tmp_path / "cut.bag"
        bag.write_bytes(lab_bag.read_bytes()[:4096])
    capsys.readouterr()
    assert run(["map", str(bag), "--out", str(out), "--force", *extra]) == 2
    _one_error_line(capsys.readouterr().err)
    assert snapshot(out) == before


def _patched_recording(monkeypatch: pytest.MonkeyPatch, fail_after: int, exc: BaseException):
    """Make ``open_recording`` yield real messages, then raise ``exc`` at scan ``fail_after``."""
    real = lio_io.open_recording

    class Failing:
        def __init__(self, rec):
            self._rec = rec

        def __getattr__(self, name):
            return getattr(self._rec, name)

        def __enter__(self):
            return self

        def __exit__(self, *a):
            self._rec.close()

        def messages(self) -> Iterator:
            n = 0
            for m in self._rec.messages():
                if isinstance(m, LidarScan):
                    if n == fail_after:
                        raise exc
                    n += 1
                yield m

    monkeypatch.setattr(lio_io, "open_recording", lambda *a, **k: Failing(real(*a, **k)))


def test_reader_failure_before_any_scan_leaves_earlier_outputs_untouched(
    lab_bag: Path, earlier: tuple[Path, dict[str, bytes]], monkeypatch: pytest.MonkeyPatch
) -> None:
    out, before = earlier
    _patched_recording(monkeypatch, 0, RecordingError("chunk 1 is corrupt"))
    with pytest.raises(RecordingError, match="chunk 1"):
        run_mapping(lab_bag, out, force=True)
    assert snapshot(out) == before


def test_reader_failure_mid_run_keeps_the_scans_before_it(
    lab_bag: Path, earlier: tuple[Path, dict[str, bytes]], monkeypatch: pytest.MonkeyPatch
) -> None:
    """A corrupt tail costs only the tail: a whole, consistent set for the scans before it."""
    out, _ = earlier
    _patched_recording(monkeypatch, 30, RecordingError("chunk 3 is corrupt"))
    res = run_mapping(lab_bag, out, force=True)
    rep = check_map_folder(out)
    assert rep["scans"] == res.report.odometry.scans == 30
    assert any("chunk 3 is corrupt" in w for w in rep["warnings"]), rep["warnings"]


def test_disk_full_while_saving_leaves_earlier_outputs_untouched(
    lab_bag: Path, earlier: tuple[Path, dict[str, bytes]], monkeypatch: pytest.MonkeyPatch
) -> None:
    import luojia_map.export.clouds as ply

    out, before = earlier

    def no_space(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(ply, "write_ply", no_space)
    with pytest.raises(OutputError, match=r"map\.ply"):
        run_mapping(lab_bag, out, max_scans=20, force=True)
    assert not leftovers(out)
    assert snapshot(out) == before


def test_disk_full_is_reported_as_an_output_error(
    lab_bag: Path,
    earlier: tuple[Path, dict[str, bytes]],
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    import luojia_map.export.clouds as ply

    out, _ = earlier

    def no_space(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(ply, "write_ply", no_space)
    code = run(["map", str(lab_bag), "--out", str(out), "--max-scans", "20", "--force"])
    line = _one_error_line(capsys.readouterr().err)
    assert code == 2 and "map.ply" in line and "No space left" in line, (code, line)


def test_ctrl_c_before_the_first_scan_keeps_earlier_outputs(
    lab_bag: Path, earlier: tuple[Path, dict[str, bytes]], monkeypatch: pytest.MonkeyPatch
) -> None:
    out, before = earlier
    _patched_recording(monkeypatch, 0, KeyboardInterrupt())
    with pytest.raises(Interrupted):
        run_mapping(lab_bag, out, force=True)
    assert snapshot(out) == before
