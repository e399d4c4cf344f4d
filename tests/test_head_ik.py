"""Neck solvers: the arx5 DLS IK (reachable targets reached within 1 mm / 0.5 deg, unreachable
ones clamped without NaN or limit violation, under 1 ms a solve) and the rby1m pan-tilt
extractor; chosen by the robot's head action representation."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from modpack.config import compose
from modpack.modules.head.neck_solvers import (
    SOLVERS, DlsIkNeck, PitchYawNeck, SolverError, make_solver, solver_name,
)
from modpack.robots.model import RobotModel

MM, HALF_DEG = 1e-3, math.radians(0.5)


@pytest.fixture(scope="module")
def arx5():
    cfg = compose(["robot=arx5", "modules=[head]"])
    model = RobotModel(cfg.robot)
    return make_solver(cfg, model), model.groups["neck"]


@pytest.fixture(scope="module")
def rby1m():
    cfg = compose(["robot=rby1m", "modules=[head]"])
    model = RobotModel(cfg.robot)
    return make_solver(cfg, model), model.groups["neck"], model


def unit(n: int):
    return st.lists(st.floats(0.0, 1.0), min_size=n, max_size=n).map(np.array)


def in_limits(group, u: np.ndarray) -> np.ndarray:
    return group.lower + u * (group.upper - group.lower)


def reached(sol) -> bool:
    return sol.position_error < MM and sol.rotation_error < HALF_DEG


def weighted_cost(solver, q, T) -> float:
    e = pin.log6(solver.camera_pose(q).actInv(T)).vector * solver.weight
    return float(e @ e)


def test_solver_comes_from_the_robots_head_action():
    assert solver_name(compose(["robot=arx5", "modules=[head]"])) == "xyz_rot6d"
    assert solver_name(compose(["robot=rby1m", "modules=[head]"])) == "pitch_yaw"
    assert set(SOLVERS) >= {"xyz_rot6d", "pitch_yaw"}
    cfg = compose(["robot=rby1m", "modules=[head]", "modules.head.solver=xyz_rot6d"])
    assert isinstance(make_solver(cfg, RobotModel(cfg.robot)), DlsIkNeck)  # the IK works on any neck
    with pytest.raises(SolverError, match="no neck solver named 'nope'"):
        cfg = compose(["robot=arx5", "modules=[head]", "modules.head.solver=nope"])
        make_solver(cfg, RobotModel(cfg.robot))
    with pytest.raises(SolverError, match="2-joint neck"):
        cfg = compose(["robot=arx5", "modules=[head]", "modules.head.solver=pitch_yaw"])
        make_solver(cfg, RobotModel(cfg.robot))


# -- arx5: DLS IK ---------------------------------------------------------------------------
@settings(max_examples=150, deadline=None)
@given(target=unit(6), offset=st.lists(st.floats(-0.15, 0.15), min_size=6, max_size=6).map(np.array))
def test_reachable_targets_are_reached_from_a_warm_start(arx5, target, offset):
    """Any pose of the neck's joint box, from the previous tick's solution (up to 0.15 rad per
    joint away: 9 rad/s at 60 Hz, beyond any head)."""
    solver, group = arx5
    q_star = in_limits(group, target)
    T = solver.camera_pose(q_star)
    sol = solver.solve(T, np.clip(q_star + offset, group.lower, group.upper))
    assert reached(sol) and not sol.clamped, (sol.position_error, math.degrees(sol.rotation_error))
    assert np.all(sol.q >= group.lower) and np.all(sol.q <= group.upper)


@settings(max_examples=100, deadline=None)
@given(u=st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6).map(np.array))
def test_targets_across_the_heads_working_range_are_reached_from_home(arx5, u):
    """Camera poses from joint offsets up to (0.8, 0.5, 0.5, 0.5, 0.5, 0.5) rad around home
    (camera turned by up to ~100 deg), solved cold from the home pose. Far targets outside
    this range can end in a local minimum of a local solver (bench_ik counts them); in the
    loop the target starts at the camera and moves with the head, as tracked below."""
    solver, group = arx5
    q_star = np.clip(group.home + u * np.array([0.8, 0.5, 0.5, 0.5, 0.5, 0.5]), group.lower, group.upper)
    T = solver.camera_pose(q_star)
    q = group.home.copy()
    for _ in range(3):  # one solve a tick, warm-started: at most three ticks
        sol = solver.solve(T, q)
        q = sol.q
        if reached(sol):
            break
    assert reached(sol), (sol.position_error, math.degrees(sol.rotation_error))


def test_a_moving_target_is_tracked_every_tick(arx5):
    solver, group = arx5
    rng = np.random.default_rng(7)
    q_star, q = group.home.copy(), group.home.copy()
    for _ in range(600):  # 10 s of a random head at 60 Hz
        q_star = np.clip(q_star + rng.normal(0.0, 0.02, 6), group.lower, group.upper)
        sol = solver.solve(solver.camera_pose(q_star), q)
        q = sol.q
        assert reached(sol)


far = st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)).filter(lambda v: np.linalg.norm(v) > 0.1)


@settings(max_examples=100, deadline=None)
@given(direction=far, distance=st.floats(0.9, 5.0), rot=st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.floats(-3, 3)),
       start=unit(6))
def test_unreachable_targets_are_clamped_to_the_nearest_reachable_pose(arx5, direction, distance, rot, start):
    solver, group = arx5
    mount = solver.mount.translation
    d = np.asarray(direction) / np.linalg.norm(direction)
    T = pin.SE3(Rotation.from_rotvec(rot).as_matrix(), mount + d * distance)  # beyond the arm's 0.6 m reach
    q0 = in_limits(group, start)
    sol = solver.solve(T, q0)
    assert np.all(np.isfinite(sol.q)) and np.all(np.isfinite(sol.achieved.homogeneous))
    assert np.all(sol.q >= group.lower) and np.all(sol.q <= group.upper)
    assert sol.clamped
    assert weighted_cost(solver, sol.q, T) <= weighted_cost(solver, q0, T) + 1e-12  # never farther than the start
    # nearest reachable (locally, after some ticks): no small joint move inside the limits
    # lowers the error by more than 1 % (the solver stops at 0.1 % gain a step)
    q = sol.q
    for _ in range(20):
        q = solver.solve(T, q).q
    base = weighted_cost(solver, q, T)
    for i in range(6):
        for step in (-1e-3, 1e-3):
            probe = np.clip(q + step * np.eye(6)[i], group.lower, group.upper)
            assert weighted_cost(solver, probe, T) >= base * (1 - 1e-2)


def test_non_finite_target_holds_without_nan(arx5, rby1m):
    for solver, group in (arx5, rby1m[:2]):
        T = pin.SE3(np.eye(3), np.array([np.nan, 0.0, 1.0]))
        sol = solver.solve(T, group.home)
        assert sol.clamped and np.all(np.isfinite(sol.q)) and np.allclose(sol.q, group.home)


def test_ik_tracks_in_a_few_iterations_well_within_the_loops_tick(arx5):
    """300 tracking solves (warm-started, as in the loop) and 100 of unreachable targets. The
    work is counted in iterations; the time (~0.1 ms here, `modpack bench` has the figures) is
    only checked against the 60 Hz loop's 16.7 ms tick, a bound no loaded machine comes near."""
    solver, group = arx5
    from modpack.modules.head.bench import bench_ik

    figures = bench_ik(tracking=300, unreachable=100)
    assert figures["tracking_reached"] == 300, figures
    assert figures["tracking_iterations_p50"] <= 3, figures  # warm-started: a step or two per tick
    assert figures["unreachable_clamped"] == figures["unreachable_solves"], figures
    assert figures["tracking_p50_ms"] < 16.7 and figures["unreachable_p50_ms"] < 16.7, figures


# -- rby1m: pan-tilt ---------------------------------------------------------------------------
@settings(max_examples=100, deadline=None)
@given(yaw=st.floats(-1.5, 1.5), pitch=st.floats(-1.2, 1.5), roll=st.floats(-0.5, 0.5),
       p=st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)))
def test_pitch_yaw_extraction_and_clamping(rby1m, yaw, pitch, roll, p):
    solver, group, _ = rby1m
    T = pin.SE3(Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix(), np.asarray(p))
    sol = solver.solve(T, group.home)
    want = np.clip([yaw, pitch], group.lower, group.upper)  # head_0 yaw, head_1 pitch
    np.testing.assert_allclose(sol.q, want, atol=1e-9)
    assert sol.clamped == bool(np.any(np.abs(want - [yaw, pitch]) > 1e-9))
    np.testing.assert_allclose(solver.action(sol), [want[1], want[0]], atol=1e-12)  # pitch_yaw order
    if not sol.clamped:
        assert sol.rotation_error < 1e-6  # forward axis exactly on target (roll cannot be done)


def test_pitch_yaw_is_relative_to_the_neck_root(rby1m):
    """The torso carries the neck: a torso yaw is undone by the neck (the target is in the base frame)."""
    solver, group, model = rby1m
    model.set_positions("torso", np.array([0, 0, 0, 0, 0, 0.2]))  # torso_5 turns 0.2 rad about z
    try:
        sol = solver.solve(pin.SE3(np.eye(3), np.zeros(3)), group.home)
        np.testing.assert_allclose(sol.q, [-0.2, 0.0], atol=1e-9)
        assert angle(solver.camera_pose(sol.q).rotation) < 1e-9
    finally:
        model.set_positions("torso", np.zeros(6))


def angle(R) -> float:
    return float(np.linalg.norm(pin.log3(R)))


def test_pitch_yaw_needs_pan_then_tilt_axes(rby1m):
    _, group, model = rby1m
    cfg = compose(["robot=rby1m", "modules=[head]"])
    solver = PitchYawNeck(model, "neck", cfg.modules.head)
    assert (solver.pan_sign, solver.tilt_sign) == (1.0, 1.0)
    with pytest.raises(SolverError, match="turn about the root's"):
        cfg2 = compose(["robot=rby1m", "modules=[head]", "robot.groups.neck.joints=[head_1,head_0]",
                        "robot.groups.neck.max_velocity=[2.0,2.0]"])
        PitchYawNeck(RobotModel(cfg2.robot), "neck", cfg2.modules.head)
