"""The ESDF-free planner: gradients, B-splines, A*, synthetic maps, CLI contract and errors."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from luojia_cli.main import run
from luojia_map.errors import ConfigError, PlanningError
from luojia_map.grid.dense import OCCUPIED, UNKNOWN, DenseGrid
from luojia_map.plan import CSV_HEADER, PlanConfig, PlanningMap, plan_path
from luojia_map.plan.astar import LatticeSearch
from luojia_map.plan.bspline import fit_bspline
from luojia_map.plan.costs import (
    DistanceField,
    PairSet,
    esdf_collision,
    feasibility,
    pair_collision,
    smoothness,
)
from luojia_map.plan.optimise import Objective

RES = 0.1
CFG = PlanConfig()


def lattice(blocked: np.ndarray, heap_budget: int = CFG.astar_heap_budget) -> LatticeSearch:
    return LatticeSearch(blocked, heap_budget=heap_budget, max_graph_edges=CFG.max_graph_edges)


def numeric_grad(f, Q: np.ndarray, h: float = 1e-6) -> np.ndarray:
    g = np.zeros_like(Q)
    for idx in np.ndindex(Q.shape):
        e = np.zeros_like(Q)
        e[idx] = h
        g[idx] = (f(Q + e)[0] - f(Q - e)[0]) / (2 * h)
    return g


def assert_grad(f, Q: np.ndarray, rtol: float = 1e-5) -> None:
    value, grad = f(Q)
    num = numeric_grad(f, Q)
    assert value > 0, "the test point must make the term active"
    scale = max(np.abs(num).max(), 1e-12)
    assert np.abs(grad - num).max() / scale < rtol


@pytest.fixture
def wiggly() -> np.ndarray:
    rng = np.random.default_rng(3)
    base = np.linspace([0, 0, 1], [4, 1, 1.5], 14)
    return base + rng.normal(scale=0.15, size=base.shape)


# ----------------------------------------------------------------------- gradients
def test_smoothness_gradient(wiggly: np.ndarray) -> None:
    assert_grad(smoothness, wiggly)


def test_feasibility_gradient(wiggly: np.ndarray) -> None:
    # ts small enough that velocity, acceleration and jerk all exceed their limits somewhere
    f = lambda Q: feasibility(Q, 0.2, 2.0, 3.0, 4.0)  # noqa: E731
    D = [np.linalg.norm(np.diff(wiggly, n=k, axis=0), axis=1) / 0.2**k for k in (1, 2, 3)]
    assert D[0].max() > 2.0 and D[1].max() > 3.0 and D[2].max() > 4.0
    assert D[0].min() < 2.0  # some rows inside the limit: the kink of F is exercised
    assert_grad(f, wiggly)


def test_pair_collision_gradient_both_branches(wiggly: np.ndarray) -> None:
    rng = np.random.default_rng(4)
    idx = np.repeat(np.arange(3, 11), 2)
    v = rng.normal(size=(len(idx), 3))
    v /= np.linalg.norm(v, axis=1)[:, None]
    # p placed so that c = s_f - d spans c < 0, 0 < c < s_f and c > s_f
    target_c = np.linspace(-0.1, 0.6, len(idx))
    sf = 0.2
    p = wiggly[idx] - (sf - target_c)[:, None] * v
    pairs = PairSet(idx=idx, p=p, v=v)
    assert_grad(lambda Q: pair_collision(Q, pairs, sf), wiggly)


def test_esdf_collision_gradient() -> None:
    rng = np.random.default_rng(5)
    field = DistanceField(rng.normal(size=(12, 10, 9)) * 0.3, np.zeros(3), RES)
    # keep points away from cell-centre planes, where trilinear slopes jump
    Q = rng.uniform(0.25, 0.75, size=(10, 3)) + 0.013
    assert_grad(lambda X: esdf_collision(X, field, 0.3), Q, rtol=1e-4)


def test_total_cost_gradient(wiggly: np.ndarray) -> None:
    cfg = PlanConfig()
    idx = np.arange(3, 11)
    v = np.tile([0.0, 1.0, 0.0], (len(idx), 1))
    pairs = PairSet(idx=idx, p=wiggly[idx] + [0.0, 0.1, 0.0], v=v)
    obj = Objective(wiggly, 0.25, cfg, cfg.lambda_collision, pairs)
    x = wiggly[3:-3].ravel()
    f0, g = obj(x)
    num = np.array([(obj(x + h)[0] - obj(x - h)[0]) / 2e-6 for h in np.eye(len(x)) * 1e-6])
    assert f0 > 0
    assert np.abs(g - num).max() / np.abs(num).max() < 1e-5


# ----------------------------------------------------------------------- B-splines, A*
def test_bspline_fit_passes_waypoints_and_derivatives_are_consistent() -> None:
    u = np.linspace(0, 1, 31)
    s = 10 * u**3 - 15 * u**4 + 6 * u**5  # rest-to-rest timing law
    way = np.stack([3 * s, np.sin(3 * s), 0.6 * s**2], axis=1)
    sp = fit_bspline(way, 0.1)
    knots = np.arange(len(way)) * 0.1
    assert np.allclose(sp.evaluate(knots[[0, -1]]), way[[0, -1]], atol=1e-8)
    assert np.allclose(sp.evaluate(knots[[0, -1]], 1), 0, atol=1e-6)  # rest at both ends
    assert np.allclose(sp.evaluate(knots[[0, -1]], 2), 0, atol=1e-5)
    assert np.abs(sp.evaluate(knots) - way).max() < 0.01
    tt = np.linspace(0.05, sp.duration - 0.05, 50)
    h = 1e-5
    for k in (1, 2):
        num = (sp.evaluate(tt + h, k - 1) - sp.evaluate(tt - h, k - 1)) / (2 * h)
        assert np.allclose(sp.evaluate(tt, k), num, atol=1e-4)
    # convex hull: the curve's speed never exceeds the largest velocity control point
    vmax_cp = np.linalg.norm(sp.derivative_control_points(1), axis=1).max()
    dense = np.linspace(0, sp.duration, 2000)
    assert np.linalg.norm(sp.evaluate(dense, 1), axis=1).max() <= vmax_cp + 1e-9


def test_astar_octile_optimal_on_empty_grid_and_detours() -> None:
    blocked = np.zeros((30, 20, 10), bool)
    s = lattice(blocked)
    path, _ = s.search(np.array([0, 0, 0]), np.array([29, 10, 4]), CFG.max_expansions)
    d = np.sort(np.abs([29, 10, 4]))
    octile = d[2] + (math.sqrt(2) - 1) * d[1] + (math.sqrt(3) - math.sqrt(2)) * d[0]
    length = np.linalg.norm(np.diff(path, axis=0), axis=1).sum()
    assert length == pytest.approx(octile, rel=1e-9)
    assert np.abs(np.diff(path, axis=0)).max() == 1  # 26-connected unit steps
    blocked[15, :, :] = True
    blocked[15, 18:, :] = False  # a gap at the far side of the wall
    s = lattice(blocked, heap_budget=50)  # forces the compiled Dijkstra path
    assert s.prepare(np.array([0, 0, 0]))
    path2, reached = s.search(np.array([0, 0, 0]), np.array([29, 0, 0]), CFG.max_expansions)
    assert reached > 1000  # Dijkstra reports every cell it settled
    assert not blocked[tuple(path2.T)].any()
    assert path2[:, 1].max() >= 18
    ref, _ = lattice(blocked, heap_budget=10**9).search(
        np.array([0, 0, 0]), np.array([29, 0, 0]), CFG.max_expansions
    )
    L = lambda p: np.linalg.norm(np.diff(p, axis=0), axis=1).sum()  # noqa: E731
    assert L(path2) == pytest.approx(L(ref), rel=1e-6)


# ------------------------------------------------------------------------ synthetic maps
def room_grid(shape=(70, 45, 28)) -> np.ndarray:
    """A closed room of occupied cells (walls, floor, ceiling), unknown inside."""
    st = np.full(shape, UNKNOWN, np.int8)
    st[[0, -1], :, :] = OCCUPIED
    st[:, [0, -1], :] = OCCUPIED
    st[:, :, [0, -1]] = OCCUPIED
    return st


def wall_with_gap() -> DenseGrid:
    st = room_grid()
    st[35, :, :] = OCCUPIED
    st[35, 28:38, 6:20] = UNKNOWN  # a 1.0 × 1.4 m doorway off-centre
    return DenseGrid(origin=np.zeros(3), resolution=RES, states=st)


def pillar_field(seed: int = 2) -> DenseGrid:
    st = room_grid((90, 60, 26))
    rng = np.random.default_rng(seed)
    X, Y = np.meshgrid(np.arange(90), np.arange(60), indexing="ij")
    for _ in range(9):
        cx, cy, r = rng.uniform(20, 70), rng.uniform(12, 48), rng.uniform(1.5, 3.0)
        st[(X - cx) ** 2 + (Y - cy) ** 2 <= r * r, :] = OCCUPIED
    return DenseGrid(origin=np.zeros(3), resolution=RES, states=st)


def check_trajectory(result, pmap: PlanningMap, cfg: PlanConfig) -> None:
    """Collision-free on the raw grid, limits within 5 %, clearance as asked, exact ends."""
    assert result.success, result.message
    sp = result.spline
    t = np.linspace(0, sp.duration, int(sp.duration * 400) + 2)
    pts = sp.evaluate(t)
    assert not pmap.is_occupied_raw(pts).any()
    speed = np.linalg.norm(sp.evaluate(t, 1), axis=1)
    acc = np.linalg.norm(sp.evaluate(t, 2), axis=1)
    jerk = np.linalg.norm(sp.evaluate(t, 3), axis=1)
    assert speed.max() <= 1.05 * cfg.max_vel
    assert acc.max() <= 1.05 * cfg.max_acc
    assert jerk.max() <= 1.05 * cfg.max_jerk
    # inflated free cells are >= inflate - 0.37 res from occupied centres (see PlanningMap)
    assert pmap.clearance(pts).min() >= cfg.inflate - 0.5 * pmap.res
    assert np.allclose(pts[0], result.start, atol=1e-6)
    assert np.allclose(pts[-1], result.goal, atol=1e-6)
    assert speed[0] < 1e-6 and speed[-1] < 1e-6
    # the setpoints are the same curve at 50 Hz
    s = result.samples
    assert np.allclose(np.diff(s.t)[:-1], 0.02)
    assert s.t[-1] == pytest.approx(sp.duration)


def test_wall_with_gap_trajectory_is_safe_and_feasible() -> None:
    cfg = PlanConfig()
    pmap = PlanningMap(wall_with_gap(), cfg)
    result = plan_path(pmap, [1.0, 1.0, 1.0], [6.0, 1.0, 1.5], cfg)
    check_trajectory(result, pmap, cfg)
    # it must go through the doorway (y in 2.8..3.8 m at the wall)
    pos = result.samples.pos
    at_wall = pos[np.argmin(np.abs(pos[:, 0] - 3.55))]
    assert 2.8 + 0.25 <= at_wall[1] <= 3.8 - 0.25
    assert result.length_m > 5.0
    assert set(result.planning_ms) >= {"search", "optimisation", "reallocation"}


def test_pillar_field_queries_are_safe_and_feasible() -> None:
    cfg = PlanConfig()
    pmap = PlanningMap(pillar_field(), cfg)
    rng = np.random.default_rng(7)
    free = pmap.free_cells()
    done = 0
    while done < 4:
        a, b = pmap.center_of(free[rng.integers(len(free), size=2)])
        if np.linalg.norm(a - b) < 4.0:
            continue
        check_trajectory(plan_path(pmap, a, b, cfg), pmap, cfg)
        done += 1


def test_esdf_variant_uses_same_pipeline() -> None:
    cfg = PlanConfig(collision="esdf")
    pmap = PlanningMap(wall_with_gap(), cfg)
    result = plan_path(pmap, [1.0, 1.0, 1.0], [6.0, 1.0, 1.5], cfg)
    check_trajectory(result, pmap, cfg)
    assert result.planning_ms["esdf"] > 0


def test_planning_errors() -> None:
    pmap = PlanningMap(wall_with_gap(), CFG)
    with pytest.raises(PlanningError, match="outside"):
        plan_path(pmap, [-1.0, 1.0, 1.0], [6.0, 1.0, 1.0])
    with pytest.raises(PlanningError, match="inside an obstacle"):
        plan_path(pmap, [1.0, 1.0, 1.0], [3.55, 1.0, 1.0])
    with pytest.raises(PlanningError, match="inflation radius"):
        plan_path(pmap, [1.0, 1.0, 1.0], [3.3, 1.0, 1.0])
    st = wall_with_gap().states.copy()
    st[35, :, :] = OCCUPIED  # close the door
    closed = PlanningMap(DenseGrid(np.zeros(3), RES, st), CFG)
    with pytest.raises(PlanningError, match="unreachable"):
        plan_path(closed, [1.0, 1.0, 1.0], [6.0, 1.0, 1.0])


def test_bad_settings_are_one_config_error() -> None:
    """PlanConfig raises ConfigError (exit code 2) naming the field; plan_path passes it on."""
    with pytest.raises(ConfigError, match=r"^max_vel must be > 0, got 0$"):
        PlanConfig(max_vel=0).validate()
    with pytest.raises(ConfigError, match=r"^inflate must be >= 0, got -0.1$"):
        plan_path(wall_with_gap(), [1.0, 1.0, 1.0], [6.0, 1.0, 1.0], PlanConfig(inflate=-0.1))
    with pytest.raises(ConfigError, match="max_speed"):
        CFG.with_overrides(max_speed=1.0)
    assert CFG.with_overrides(max_vel=1.5).max_vel == 1.5 and CFG.max_vel == 2.0
    assert ConfigError("x").exit_code == 2


# ------------------------------------------------------------------------------- CLI
def write_room_ply(path, door: bool = True) -> None:
    """A 6 × 4 × 2.5 m room with an inner wall at x = 3 (a door at y 1.5..2.5 if door)."""
    import open3d as o3d

    def plane(lo, hi, step=0.04):
        ax = [
            np.arange(a, b + 1e-9, step) if b > a else np.array([a])
            for a, b in zip(lo, hi, strict=True)
        ]
        g = np.meshgrid(*ax, indexing="ij")
        return np.stack([x.ravel() for x in g], 1)

    L, W, H = 6.0, 4.0, 2.5
    parts = [
        plane((0, 0, 0), (L, W, 0)),
        plane((0, 0, H), (L, W, H)),
        plane((0, 0, 0), (0, W, H)),
        plane((L, 0, 0), (L, W, H)),
        plane((0, 0, 0), (L, 0, H)),
        plane((0, W, 0), (L, W, H)),
    ]
    wall = plane((3, 0, 0), (3, W, H))
    if door:
        wall = wall[~((wall[:, 1] > 1.5) & (wall[:, 1] < 2.5) & (wall[:, 2] < 2.0))]
    parts.append(wall)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.vstack(parts)))
    assert o3d.io.write_point_cloud(str(path), cloud)


@pytest.fixture(scope="module")
def room_ply(tmp_path_factory):
    d = tmp_path_factory.mktemp("room")
    write_room_ply(d / "room.ply")
    write_room_ply(d / "closed.ply", door=False)
    return d


def test_cli_plan_outputs(room_ply, tmp_path) -> None:
    out = tmp_path / "p"
    args = ["plan", "--map", str(room_ply / "room.ply"), "--start", "1,1,1", "--goal", "5,3,1.2"]
    assert run([*args, "--out", str(out)]) == 0
    lines = (out / "plan.csv").read_text().splitlines()
    assert lines[0] == CSV_HEADER
    rows = np.loadtxt(out / "plan.csv", delimiter=",", skiprows=1)
    assert np.allclose(np.diff(rows[:-1, 0]), 0.02)
    assert np.allclose(rows[0, 1:4], [1, 1, 1]) and np.allclose(rows[-1, 1:4], [5, 3, 1.2])
    summary = json.loads((out / "plan.json").read_text())
    for key in ("success", "length_m", "duration_s", "max_speed", "max_acc", "min_clearance_m"):
        assert key in summary
    assert summary["success"] is True
    assert set(summary["planning_ms"]) >= {"search", "optimisation", "reallocation"}
    assert summary["iterations"] > 0
    assert summary["max_speed"] <= 2.0 * 1.05 and summary["max_acc"] <= 3.0 * 1.05
    assert summary["duration_s"] == pytest.approx(rows[-1, 0])
    # speed column agrees with the positions (finite differences at 50 Hz)
    v_num = np.diff(rows[:, 1:4], axis=0) / 0.02
    v_mid = 0.5 * (rows[1:, 4:7] + rows[:-1, 4:7])
    assert np.abs(v_num - v_mid)[:-1].max() < 0.02
    assert (out / "plan.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # no silent overwrite; --force replaces
    assert run([*args, "--out", str(out)]) == 2
    assert run([*args, "--out", str(out), "--force", "--max-vel", "1.0"]) == 0
    assert json.loads((out / "plan.json").read_text())["max_speed"] <= 1.05


def test_cli_exit_codes(room_ply, tmp_path, capsys) -> None:
    m = str(room_ply / "room.ply")
    base = ["plan", "--map", m, "--out", str(tmp_path / "x"), "--force"]
    assert run([*base, "--start", "1,1,1", "--goal", "3,1,1.2"]) == 3  # goal in the wall
    assert run([*base, "--start", "-2,1,1", "--goal", "5,3,1.2"]) == 3  # start outside
    assert run([*base, "--start", "1,1,1", "--goal", "5,3,0.1"]) == 3  # goal within inflation
    closed = ["plan", "--map", str(room_ply / "closed.ply"), "--out", str(tmp_path / "y")]
    assert run([*closed, "--start", "1,1,1", "--goal", "5,3,1.2"]) == 3  # unreachable
    assert run([*base, "--start", "1,1", "--goal", "5,3,1.2"]) == 2  # malformed
    assert run([*base, "--start", "1,1,1"]) == 2  # no goal
    assert run(["plan", "--map", str(tmp_path / "nope.ply"), "--pairs", "2"]) == 2
    capsys.readouterr()
    assert run([*base, "--start", "1,1,1", "--goal", "5,3,1.2", "--max-vel", "0"]) == 2
    assert capsys.readouterr().err.strip() == (
        "error: Invalid value for '--max-vel': must be in [0.01, 100], got 0.0 "
        "(see 'luojia plan -h')"
    )


def test_cli_pairs_table(room_ply, tmp_path) -> None:
    out = tmp_path / "q"
    args = ["plan", "--map", str(room_ply / "room.ply"), "--pairs", "4", "--seed", "1"]
    assert run([*args, "--out", str(out)]) == 0
    with open(out / "pairs.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 4
    assert all(r["success"] == "True" for r in rows)
    assert all(float(r["min_clearance_m"]) >= 0.3 - 0.05 for r in rows)
    summary = json.loads((out / "pairs.json").read_text())
    assert summary["done"] == 4 and summary["success_rate"] == 1.0
    assert summary["planning_ms"]["median"] > 0


def test_lbfgs_reaches_the_minimum_of_a_quadratic_and_rosenbrock() -> None:
    from luojia_map.plan.lbfgs import minimize_lbfgs

    rng = np.random.default_rng(0)
    A = rng.normal(size=(40, 40))
    H = A @ A.T / 40 + 0.1 * np.eye(40)
    b = rng.normal(size=40)
    res = minimize_lbfgs(
        lambda x: (0.5 * x @ H @ x - b @ x, H @ x - b),
        np.zeros(40),
        memory=16,
        gtol=1e-9,
        ftol=0,
        max_iter=500,
    )
    assert np.allclose(res.x, np.linalg.solve(H, b), atol=1e-6)

    def rosen(x):
        f = 100 * (x[1] - x[0] ** 2) ** 2 + (1 - x[0]) ** 2
        g = np.array([-400 * x[0] * (x[1] - x[0] ** 2) - 2 * (1 - x[0]), 200 * (x[1] - x[0] ** 2)])
        return f, g

    res = minimize_lbfgs(rosen, np.array([-1.2, 1.0]), memory=16, gtol=1e-8, ftol=0, max_iter=1000)
    assert np.allclose(res.x, [1.0, 1.0], atol=1e-5)
    stop = minimize_lbfgs(
        rosen,
        np.array([-1.2, 1.0]),
        memory=CFG.lbfgs_memory,
        max_iter=CFG.lbfgs_max_iter,
        gtol=CFG.lbfgs_gtol,
        ftol=CFG.lbfgs_ftol,
        callback=lambda x, it: it >= 3,
    )
    assert stop.stopped and stop.nit == 3


def test_cli_pairs_ctrl_c_keeps_rows_done(room_ply, tmp_path) -> None:
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    exe = Path(sys.executable).parent / "luojia"
    out = tmp_path / "int"
    cmd = [str(exe), "plan", "--map", str(room_ply / "room.ply"), "--pairs", "100000"]
    proc = subprocess.Popen([*cmd, "--out", str(out)], stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    # The query loop holds the folder's lock for its whole run (the overwrite pre-check
    # only for milliseconds): once the lock has stood for 1 s, queries are being planned.
    lock = out / ".luojia.lock"
    held_since = None
    while time.time() < deadline and proc.poll() is None:
        now = time.time()
        held_since = (held_since or now) if lock.exists() else None
        if held_since is not None and now - held_since > 1.0:
            break
        time.sleep(0.05)
    time.sleep(1.0)
    assert proc.poll() is None, proc.stderr.read()
    proc.send_signal(signal.SIGINT)
    code = proc.wait(timeout=max(deadline - time.time(), 5))
    assert code == 130
    summary = json.loads((out / "pairs.json").read_text())
    assert summary["interrupted"] is True and summary["requested"] == 100000
    with open(out / "pairs.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == summary["done"] >= 1
    assert not (out / ".luojia.lock").exists()


def test_library_api_for_the_demo(tmp_path) -> None:
    from luojia_map.errors import OutputError
    from luojia_map.plan import write_plan_outputs

    grid = wall_with_gap()
    result = plan_path(grid, (1.0, 3.0, 1.2), (6.0, 3.5, 1.2), PlanConfig(max_vel=1.0))
    assert result.success and result.max_speed <= 1.0 * 1.05
    paths = write_plan_outputs(result, tmp_path / "demo")
    assert set(paths) == {"csv", "json", "png", "html"}
    rows = np.loadtxt(paths["csv"], delimiter=",", skiprows=1)
    assert rows.shape[1] == 11 and len(rows) == len(result.samples.t)
    with pytest.raises(OutputError):
        write_plan_outputs(result, tmp_path / "demo")
    assert json.loads(paths["json"].read_text())["map"]["unknown_cells"] == "free"


def test_raycast_grid_keeps_unknown_blocked() -> None:
    from luojia_map.grid.dense import FREE

    st = np.full((60, 40, 20), UNKNOWN, np.int8)
    st[5:55, 5:15, 5:15] = FREE  # an L-shaped surveyed corridor; the rest was never seen
    st[40:55, 5:35, 5:15] = FREE
    pmap = PlanningMap(DenseGrid(np.zeros(3), RES, st), PlanConfig(inflate=0.2))
    assert pmap.unknown_policy == "occupied"
    result = plan_path(pmap, (1.0, 1.0, 1.0), (4.75, 3.0, 1.0), PlanConfig(inflate=0.2))
    assert result.success
    idx = pmap.index_of(result.spline.sample_dense(0.02)[1])
    assert np.all(st[idx[:, 0], idx[:, 1], idx[:, 2]] == FREE)
    with pytest.raises(PlanningError, match="unknown space"):
        plan_path(pmap, (1.0, 3.0, 1.0), (4.75, 3.0, 1.0), PlanConfig(inflate=0.2))


def test_random_queries_avoid_the_unknown_outside_of_a_bare_cloud() -> None:
    from luojia_map.plan import random_queries

    # a closed 3 x 3 x 2 m room inside a larger box of unknown (outside) space
    st = np.full((80, 80, 40), UNKNOWN, np.int8)
    st[0, 0, 0] = st[-1, -1, -1] = OCCUPIED  # the cloud's extent makes the box
    room = np.zeros_like(st, bool)
    room[20:50, 20:50, 10:30] = True
    room[21:49, 21:49, 11:29] = False
    st[room] = OCCUPIED
    pmap = PlanningMap(DenseGrid(np.zeros(3), RES, st), CFG)
    _, enclosed = pmap.query_region()
    assert enclosed
    queries = random_queries(pmap, 20, np.random.default_rng(0), min_distance=0.5)
    pts = np.array([p for q in queries for p in q])
    assert np.all((pts > [2.0, 2.0, 1.0]) & (pts < [5.0, 5.0, 3.0]))


def test_unanswered_query_row_has_empty_figures(tmp_path) -> None:
    from luojia_map.outputs import OutputDir
    from luojia_map.plan import write_query_table
    from luojia_map.plan.outputs import QUERY_COLUMNS, query_row

    msg = "goal (4.00, 5.00, 6.00) is inside an obstacle"
    row = query_row(3, np.array([1.0, 2.00004, 3.0]), np.array([4.0, 5.0, 6.0]), msg)
    with OutputDir(tmp_path / "q", ["pairs.csv", "pairs.json"]) as od:
        write_query_table([row], od, requested=2, extra={"seed": 7})
    with open(tmp_path / "q" / "pairs.csv", newline="") as fh:
        assert fh.readline() == ",".join(QUERY_COLUMNS) + "\r\n"
        fh.seek(0)
        (got,) = list(csv.DictReader(fh))
    ends = ["3", "1", "2", "3", "4", "5", "6", "False", msg]  # %.6g, as every figure
    assert got == dict(zip(QUERY_COLUMNS, ends + [""] * (len(QUERY_COLUMNS) - 9), strict=True))
    summary = json.loads((tmp_path / "q" / "pairs.json").read_text())
    assert summary["requested"] == 2 and summary["done"] == 1 and summary["succeeded"] == 0
    assert summary["success_rate"] == 0.0 and summary["seed"] == 7
    assert summary["planning_ms"] == {"min": None, "median": None, "p95": None, "max": None}
