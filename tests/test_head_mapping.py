"""The head mapping (paper 3.2.3) and the per-tick controller: equations, decoupling of base
and head motion on both robots, holding on stale poses, re-engaging without a jump."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from modpack.config import compose
from modpack.modules.head.controller import BaseHistory, HeadController
from modpack.modules.head.fake_headset import NECK_PIVOT, ScriptedHead
from modpack.modules.head.headset import HeadPose
from modpack.modules.head.mapping import (
    DEFAULT_BASIS, HeadMapping, MappingError, angle_between, base_pose, change_basis, check_basis,
    headset_pose_for, matrix_from_rot6d, pose_from_xyz_rot6d, relative_motion, rot6d_from_matrix, xyz_rot6d,
)
from modpack.modules.head.neck_solvers import make_solver
from modpack.robots.model import RobotModel

B = np.asarray(DEFAULT_BASIS)
DT = 1.0 / 60.0
angles = st.floats(-math.pi, math.pi)
small = st.floats(-1.0, 1.0)


def rotation(rx, ry, rz) -> np.ndarray:
    return Rotation.from_rotvec([rx, ry, rz]).as_matrix()


# -- the equations ---------------------------------------------------------------------------
@settings(max_examples=60, deadline=None)
@given(st.tuples(small, small, small), st.tuples(small, small, small), st.tuples(small, small, small),
       st.tuples(small, small, small))
def test_relative_motion_and_basis_change_are_the_papers(r1, p1, r2, p2):
    T_s = pin.SE3(rotation(*r1), np.array(p1))
    T_c = pin.SE3(rotation(*r2), np.array(p2))
    T_rel = relative_motion(T_s, T_c)
    np.testing.assert_allclose(T_rel.homogeneous, np.linalg.inv(T_s.homogeneous) @ T_c.homogeneous, atol=1e-12)
    T_r = change_basis(T_rel, B)
    np.testing.assert_allclose(T_r.rotation, B @ T_rel.rotation @ B.T, atol=1e-12)
    np.testing.assert_allclose(T_r.translation, B @ T_rel.translation, atol=1e-12)
    # a change of basis preserves composition: motions chain the same way in both frames
    np.testing.assert_allclose(change_basis(T_s * T_c, B).homogeneous,
                               (change_basis(T_s, B) * change_basis(T_c, B)).homogeneous, atol=1e-12)


def test_default_basis_maps_the_avp_head_frame_to_the_camera_frame():
    # avp-stream head frame: x right, y forward, z up; camera: x forward, y left, z up.
    np.testing.assert_allclose(B @ [0, 1, 0], [1, 0, 0])  # forward
    np.testing.assert_allclose(B @ [1, 0, 0], [0, -1, 0])  # right
    np.testing.assert_allclose(B @ [0, 0, 1], [0, 0, 1])  # up
    # turning the head left (about its up axis) turns the camera left by the same angle
    T_rel = pin.SE3(Rotation.from_euler("z", 0.3).as_matrix(), np.zeros(3))
    np.testing.assert_allclose(Rotation.from_matrix(change_basis(T_rel, B).rotation).as_euler("ZYX"), [0.3, 0, 0], atol=1e-12)


@pytest.mark.parametrize("bad", [np.eye(3) * 2, np.diag([1.0, 1.0, -1.0]), np.ones((3, 3)), np.eye(4)])
def test_basis_must_be_a_rotation(bad):
    with pytest.raises(MappingError):
        check_basis(bad)


@settings(max_examples=60, deadline=None)
@given(st.tuples(small, small, small), st.tuples(small, small, small))
def test_rot6d_round_trips(r, p):
    R = rotation(*r)
    np.testing.assert_allclose(matrix_from_rot6d(rot6d_from_matrix(R)), R, atol=1e-12)
    T = pin.SE3(R, np.array(p))
    v = xyz_rot6d(T)
    assert v.shape == (9,)
    np.testing.assert_allclose(pose_from_xyz_rot6d(v).homogeneous, T.homogeneous, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(st.tuples(small, small, small), st.tuples(small, small, small), st.tuples(small, small, small),
       st.tuples(small, small, small), st.tuples(small, small, small))
def test_the_inverse_model_gives_back_the_camera_motion(r0, p0, r1, p1, rw):
    """headset_pose_for is what the scripted headset sends: the mapping must undo it."""
    T_H_W = pin.SE3(rotation(*rw), np.array(p1))
    T_W_c0 = pin.SE3(rotation(*r0), np.array(p0))
    T_W_c1 = T_W_c0 * pin.SE3(rotation(*r1), np.array(p1) * 0.1)
    mapping = HeadMapping(B)
    mapping.engage(headset_pose_for(T_W_c0, B, T_H_W), pin.SE3.Identity(), T_W_c0)
    np.testing.assert_allclose(mapping.target(headset_pose_for(T_W_c1, B, T_H_W)).homogeneous, T_W_c1.homogeneous, atol=1e-9)


def test_base_history_reads_while_the_bus_thread_adds():
    """The head module's bus thread adds base states (and trims the old ones) while its loop
    reads: an unguarded read between an add's appends found a pose missing (IndexError in a run)."""
    import sys
    import threading
    import time

    h = BaseHistory(horizon=0.05)
    stop, errors = threading.Event(), []

    def bus_thread():
        k = 0
        try:
            while not stop.is_set():
                k += 1
                h.add(k * 0.001, k * 0.001, [k * 1e-3, 0.0, 0.0])
        except Exception as err:
            errors.append(err)

    switch = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # the threads interleave every few bytecodes, as on a busy host
    thread = threading.Thread(target=bus_thread)
    thread.start()
    try:
        end, reads = time.monotonic() + 2.0, 0
        while time.monotonic() < end:
            newest = h.stamps[-1] if h.stamps else 0.0
            pose = h.at(newest - 0.0005)  # between the two newest: where an add is half done
            assert pose is None or np.all(np.isfinite(pose))
            reads += 1
    finally:
        stop.set()
        thread.join()
        sys.setswitchinterval(switch)
    assert not errors and reads > 100, (errors, reads)


def test_base_history_interpolates_extrapolates_and_wraps_yaw():
    h = BaseHistory(max_extrapolation=0.05)
    clock = 100.0  # the publisher's clock runs 100 s behind ours; transport takes 1 to 30 ms
    h.add(clock + 1.001, 1.0, [0.0, 0.0, math.pi - 0.1])
    h.add(clock + 2.030, 2.0, [1.0, 2.0, -math.pi + 0.1], [1.0, 0.0, 0.5])  # a late arrival
    h.add(clock + 3.0, 3.0, [np.nan, 0.0, 0.0])  # ignored
    assert h.offset == pytest.approx(clock + 0.001)  # smallest delay: not fooled by the late one
    np.testing.assert_allclose(h.at(clock + 1.501)[:2], [0.5, 1.0])
    assert abs(abs(h.at(clock + 1.501)[2]) - math.pi) < 1e-9  # the short way, through +-pi
    ahead = h.at(clock + 2.001 + 0.02)  # 20 ms past the newest: moved on with its velocity
    c, s = math.cos(-math.pi + 0.1), math.sin(-math.pi + 0.1)
    np.testing.assert_allclose(ahead, [1.0 + 0.02 * c, 2.0 + 0.02 * s, -math.pi + 0.1 + 0.01])
    np.testing.assert_allclose(h.at(clock + 9.0), h.at(clock + 2.001 + 0.05))  # extrapolation is capped
    np.testing.assert_allclose(h.at(0.0), [0.0, 0.0, math.pi - 0.1])


# -- the controller on both robots -------------------------------------------------------------
@pytest.fixture(scope="module", params=["arx5", "rby1m"])
def rig(request):
    cfg = compose([f"robot={request.param}", "modules=[head]"])
    model = RobotModel(cfg.robot)
    solver = make_solver(cfg, model)
    group = model.groups[cfg.robot.head_group]
    return cfg.robot.name, solver, group


def controller(solver, group, reengage_after: float = 0.5) -> HeadController:
    return HeadController(solver, HeadMapping(B), timeout=0.1, max_acceleration=group.max_acceleration,
                          reengage_after=reengage_after)


def camera_home(solver, group) -> pin.SE3:
    return solver.camera_pose(group.home)


def run(ctrl, group, poses_and_bases):
    """Feed (T_c, T_W_b) per tick as fresh poses; the follower reaches each command (kinematic)."""
    q = group.home.copy()
    out = []
    for i, (T_c, T_W_b) in enumerate(poses_and_bases):
        now = i * DT
        cmd = ctrl.step(now, HeadPose(T_c.homogeneous, now, i + 1), T_W_b, q)
        q = cmd.q.copy()
        out.append(cmd)
    return out


base_motion = st.tuples(
    st.floats(-0.5, 0.5), st.floats(-0.3, 0.3), st.floats(-1.5, 1.5),  # vx, vy (m/s, base frame), wz (rad/s)
    st.floats(-2.0, 2.0), st.floats(-2.0, 2.0), angles,  # start x, y, yaw
    st.tuples(angles, st.floats(-3.0, 3.0), st.floats(-3.0, 3.0)),  # headset world: yaw, x, y
)


def walk(vx, vy, wz, x0, y0, yaw0, seconds=2.0):
    """Base poses of a body that turns and translates at constant rates (odometry frame)."""
    x, y, yaw = x0, y0, yaw0
    for _ in range(int(seconds / DT)):
        yield base_pose(x, y, yaw)
        c, s = math.cos(yaw), math.sin(yaw)
        x, y, yaw = x + (c * vx - s * vy) * DT, y + (s * vx + c * vy) * DT, yaw + wz * DT


@settings(max_examples=12, deadline=None)
@given(motion=base_motion)
def test_base_turning_and_translating_with_the_head_still_keeps_the_neck_still(rig, motion):
    name, solver, group = rig
    vx, vy, wz, x0, y0, yaw0, (hyaw, hx, hy) = motion
    T_H_W = pin.SE3(Rotation.from_euler("z", hyaw).as_matrix(), np.array([hx, hy, 1.2]))
    T_b_c0 = camera_home(solver, group)
    ticks = [(headset_pose_for(T_W_b * T_b_c0, B, T_H_W), T_W_b) for T_W_b in walk(vx, vy, wz, x0, y0, yaw0)]
    for cmd in run(controller(solver, group), group, ticks):
        reached = solver.camera_pose(cmd.q)
        assert angle_between(reached.rotation, T_b_c0.rotation) < math.radians(0.5)
        assert np.max(np.abs(cmd.q - group.home)) < math.radians(0.5)
        if name == "arx5":  # a 2-DoF neck cannot translate; a 6-DoF one must not
            assert np.linalg.norm(reached.translation - T_b_c0.translation) < 0.005


def head_turn(yaw: float, pitch: float, pivot=NECK_PIVOT) -> pin.SE3:
    turn = pin.SE3(Rotation.from_euler("ZY", [yaw, pitch]).as_matrix(), np.zeros(3))
    p = pin.SE3(np.eye(3), np.asarray(pivot, float))
    return p * turn * p.inverse()


@settings(max_examples=12, deadline=None)
@given(yaw_amp=st.floats(0.05, 0.45), pitch_amp=st.floats(0.05, 0.3), still_body=st.tuples(st.floats(-2, 2), st.floats(-2, 2), angles),
       walking=st.booleans())
def test_the_neck_follows_the_head_with_the_body_still_or_walking(rig, yaw_amp, pitch_amp, still_body, walking):
    """Head turning: the camera turns with it (the body still, or walking and turning: the
    neck does the head's motion only)."""
    name, solver, group = rig
    T_b_c0 = camera_home(solver, group)
    bases = list(walk(0.3, 0.0, 0.8, *still_body)) if walking else [base_pose(*still_body)] * int(2.0 / DT)
    ticks, expected = [], []
    for i, T_W_b in enumerate(bases):
        t = i * DT
        yaw, pitch = yaw_amp * math.sin(2 * math.pi * t / 2.0), pitch_amp * math.sin(2 * math.pi * t)
        motion = head_turn(yaw, pitch) if name == "arx5" else head_turn(yaw, pitch, np.zeros(3))
        ticks.append((headset_pose_for(T_W_b * T_b_c0 * motion, B), T_W_b))
        expected.append((T_b_c0 * motion, yaw, pitch))
    for cmd, (T_want, yaw, pitch) in zip(run(controller(solver, group), group, ticks), expected):
        reached = solver.camera_pose(cmd.q)
        assert angle_between(reached.rotation, T_want.rotation) < math.radians(0.5)
        if name == "arx5":
            assert np.linalg.norm(reached.translation - T_want.translation) < 0.001
        else:
            np.testing.assert_allclose(cmd.q, [yaw, pitch], atol=math.radians(0.5))  # head_0 yaw, head_1 pitch


def test_scripted_head_is_the_inverse_model(rig):
    name, solver, group = rig
    T_b_c0 = camera_home(solver, group)
    body = (0.4, -0.2, 0.9)
    head = ScriptedHead(B, T_b_c0.homogeneous, amplitude=0.3, period=6.0, body=lambda: body)
    ctrl = controller(solver, group)
    T_W_b = base_pose(*body)
    q = group.home.copy()
    for i in range(120):
        now = i * DT
        cmd = ctrl.step(now, HeadPose(head(now), now, i + 1), T_W_b, q)
        q = cmd.q
        T_want = T_b_c0 * head.head_motion(now)
        assert angle_between(solver.camera_pose(q).rotation, T_want.rotation) < math.radians(0.5)


def test_stale_pose_holds_and_fresh_pose_reengages_without_a_jump(rig):
    """With reengage_after 0 every hold ends in a new reference (the default does so after a
    gap of over 0.5 s: the headset taken off, a reconnect)."""
    name, solver, group = rig
    ctrl = controller(solver, group, reengage_after=0.0)
    T_b_c0 = camera_home(solver, group)
    q = group.home.copy()
    # no pose yet: hold where the neck is
    cmd = ctrl.step(0.0, None, pin.SE3.Identity(), q)
    assert cmd.holding and np.allclose(cmd.q, q)
    # fresh poses: the head turns 0.2 rad
    for i in range(30):
        now = 0.1 + i * DT
        T_c = headset_pose_for(T_b_c0 * head_turn(0.2 * i / 29, 0.0, np.zeros(3)), B)
        cmd = ctrl.step(now, HeadPose(T_c.homogeneous, now, i), pin.SE3.Identity(), q)
        q = cmd.q
    assert not cmd.holding
    turned = q.copy()
    last_pose = HeadPose(T_c.homogeneous, now, 99)
    # the stream stops: after head.timeout the neck holds where it can stop (moving at 1 rad/s)
    velocity = np.full(group.dof, 1.0)
    stale = ctrl.step(now + 0.2, last_pose, pin.SE3.Identity(), turned, velocity)
    assert stale.holding
    expected = np.clip(turned + velocity * np.abs(velocity) / (2 * group.max_acceleration), group.lower, group.upper)
    np.testing.assert_allclose(stale.q, expected)
    again = ctrl.step(now + 0.5, last_pose, pin.SE3.Identity(), expected, np.zeros(group.dof))
    np.testing.assert_allclose(again.q, expected)  # latched, not re-computed
    # the operator has turned away meanwhile; a fresh pose re-references: no jump
    T_c = headset_pose_for(T_b_c0 * head_turn(-0.6, 0.3, np.zeros(3)), B)
    back = ctrl.step(1.0, HeadPose(T_c.homogeneous, 1.0, 100), pin.SE3.Identity(), expected)
    assert back.engaged_now and not back.holding
    np.testing.assert_allclose(back.q, expected, atol=1e-4)
    assert ctrl.engagements == 2
    # stale again while moving, and fresh again before the neck has come to rest: the command
    # starts from the stop point it was braking to, not from the joints measured on the way
    stale = ctrl.step(1.2, HeadPose(T_c.homogeneous, 1.0, 100), pin.SE3.Identity(), back.q, velocity)
    braking = 0.5 * (back.q + stale.q)  # half way there
    T_c = headset_pose_for(T_b_c0 * head_turn(0.1, -0.1, np.zeros(3)), B)
    resumed = ctrl.step(1.25, HeadPose(T_c.homogeneous, 1.25, 101), pin.SE3.Identity(), braking)
    assert resumed.engaged_now
    np.testing.assert_allclose(resumed.q, stale.q, atol=1e-4)


@pytest.mark.parametrize("gap", [0.15, 0.3, 0.45])
def test_a_short_gap_in_the_stream_keeps_the_reference_so_the_camera_stays_with_the_head(rig, gap):
    """The head turns at 1 rad/s and the stream stops for `gap` s (a loaded host, a Wi-Fi
    hiccup): the neck holds, and the first pose after the gap is followed through the same
    reference, so the camera looks where the head does. Re-referencing at the hold (what
    every hold did) shifted the camera's yaw by the head's turn during the gap for good: a
    make test-loaded run's head turn spanned (-0.419, 0.18) rad for the head's +-0.3."""
    name, solver, group = rig
    T_b_c0 = camera_home(solver, group)
    for reengage_after, keeps in ((0.5, True), (0.0, False)):
        ctrl = controller(solver, group, reengage_after=reengage_after)
        q = group.home.copy()
        yaw = lambda t: 0.3 * math.sin(t)  # noqa: E731 (1 rad/s through 0 at t = 0)
        t, i = -0.5, 0
        while t < 1.0:
            i += 1
            in_gap = 0.0 < t < gap
            if in_gap:  # the last pose before the gap stays the newest
                pose = last
            else:
                pose = HeadPose(headset_pose_for(T_b_c0 * head_turn(yaw(t), 0.0), B).homogeneous, t, i)
            cmd = ctrl.step(t, pose, pin.SE3.Identity(), q)
            q = cmd.q
            if not in_gap:
                last = pose
            t += DT
        want = yaw(t - DT) - yaw(-0.5)  # the camera at home when the head was at yaw(-0.5)
        got = Rotation.from_matrix(T_b_c0.rotation.T @ solver.camera_pose(q).rotation).as_euler("ZYX")[0]
        if keeps:
            assert abs(got - want) < math.radians(0.5), (got, want)
            assert ctrl.engagements == 1
        else:
            assert abs(got - want) > 0.5 * (yaw(gap) - yaw(0.1)), "without it the camera is off by the turn during the gap"
            assert ctrl.engagements == 2


def test_after_a_tracking_jump_of_the_headset_the_neck_engages_again_where_it_is(rig):
    """The head's pose jumps (a recentre; the expert's head put back at an episode's reset,
    where the neck was commanded 0.5 m behind the robot): the pose after it, flagged by the
    headset client with a new epoch, engages again where the neck is."""
    name, solver, group = rig
    T_b_c0 = camera_home(solver, group)
    looking = headset_pose_for(T_b_c0 * head_turn(0.6, 0.2), B)
    home = headset_pose_for(T_b_c0, B)
    for epoch in (0, 1):
        ctrl = controller(solver, group)
        q = group.home.copy()
        for i in range(10):  # engaged while the head looks away, the neck at home
            q = ctrl.step(i * DT, HeadPose(looking.homogeneous, i * DT, i + 1), pin.SE3.Identity(), group.home).q
        now = 10 * DT
        cmd = ctrl.step(now, HeadPose(home.homogeneous, now, 11, epoch), pin.SE3.Identity(), group.home.copy())
        reach = float(np.max(np.abs(cmd.q - group.home)))
        if epoch:
            assert cmd.engaged_now and reach < 1e-3, reach
        else:
            assert reach > 0.3, "without it the neck turns by the jump (what the test is for)"


def test_a_gap_longer_than_reengage_after_references_afresh_at_the_hold(rig):
    """The default 0.5 s: poses back after 0.6 s (the headset taken off and on) engage again
    where the neck holds, although the head turned meanwhile; back after 0.4 s they carry on."""
    name, solver, group = rig
    T_b_c0 = camera_home(solver, group)
    for gap, again in ((0.6, True), (0.4, False)):
        ctrl = controller(solver, group)
        q = group.home.copy()
        pose = HeadPose(headset_pose_for(T_b_c0, B).homogeneous, 0.0, 1)
        for i in range(10):
            q = ctrl.step(i * DT, HeadPose(pose.matrix, i * DT, i + 1), pin.SE3.Identity(), q).q
        last = 9 * DT
        held = ctrl.step(last + 0.2, HeadPose(pose.matrix, last, 10), pin.SE3.Identity(), q)
        assert held.holding
        turned = headset_pose_for(T_b_c0 * head_turn(0.4, 0.0), B).homogeneous
        cmd = ctrl.step(last + gap, HeadPose(turned, last + gap, 11), pin.SE3.Identity(), held.q)
        moved = float(np.max(np.abs(cmd.q - held.q)))
        assert cmd.engaged_now is again
        assert (moved < 1e-4) if again else (moved > 0.1), moved


def test_a_new_epoch_during_a_hold_engages_where_the_neck_stops(rig):
    """A jump flagged while the neck holds (braking at 1 rad/s): the new reference is the
    stopping point the neck is braking to, so the command does not step back."""
    name, solver, group = rig
    T_b_c0 = camera_home(solver, group)
    ctrl = controller(solver, group)
    q = group.home.copy()
    pose = headset_pose_for(T_b_c0, B).homogeneous
    for i in range(10):
        q = ctrl.step(i * DT, HeadPose(pose, i * DT, i + 1), pin.SE3.Identity(), q).q
    velocity = np.full(group.dof, 1.0)
    held = ctrl.step(0.5, HeadPose(pose, 9 * DT, 10), pin.SE3.Identity(), q, velocity)
    assert held.holding
    jumped = headset_pose_for(T_b_c0 * head_turn(1.0, 0.3), B).homogeneous
    cmd = ctrl.step(0.55, HeadPose(jumped, 0.55, 11, epoch=1), pin.SE3.Identity(), q + 0.02, velocity)
    assert cmd.engaged_now and not cmd.holding
    np.testing.assert_allclose(cmd.q, held.q, atol=1e-4)


def test_after_an_odometry_jump_the_neck_engages_again_where_it_is(rig):
    """A simulated world's reset puts the base 0.43 m back and the neck home while the headset
    streams on: the world target engaged in the old odometry made the neck reach 0.43 m ahead
    (in a make test-loaded run it stretched 19 cm up into its limits, and the next recorded
    episode began there). Re-referenced, the neck stays where the reset put it."""
    name, solver, group = rig
    T_b_c0 = camera_home(solver, group)
    before, after = base_pose(0.408, 0.09, 0.0), base_pose(-0.024, 0.006, 0.3)  # (turned too: the rby1m neck only turns)
    T_c = headset_pose_for(before * T_b_c0, B)  # the head still, the body at the counter
    for rereference in (False, True):
        ctrl = controller(solver, group)
        q = group.home.copy()
        for i in range(10):
            q = ctrl.step(i * DT, HeadPose(T_c.homogeneous, i * DT, i + 1), before, q).q
        if rereference:
            ctrl.rereference()
        now = 10 * DT
        cmd = ctrl.step(now, HeadPose(T_c.homogeneous, now, 11), after, group.home.copy())
        reach = float(np.max(np.abs(cmd.q - group.home)))
        if rereference:
            assert cmd.engaged_now and reach < 1e-3, reach
        else:
            assert reach > 0.05, "without it the neck reaches for the old odometry's target (what the test is for)"
