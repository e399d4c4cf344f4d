"""The head module end to end, in real processes: `modpack teleop ... operator=scripted` on
both robots, and a run against a fake headset driven by this test (the real client in the
module connects to it over gRPC) that checks the decoupling with the base really moving,
the neck following the head, and hold / re-engage on a stale stream."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from modpack.bus import Bus, BusSettings
from modpack.bus.messages import BaseCommand, BaseState
from modpack.config import compose
from modpack.modules.head.controller import BaseHistory
from modpack.modules.head.fake_headset import FakeHeadset, pick_loopback_address
from modpack.modules.head.mapping import DEFAULT_BASIS, angle_between, headset_pose_for, pose_from_xyz_rot6d
from modpack.modules.head.messages import TARGET_STREAM, HeadTarget
from modpack.modules.head.neck_solvers import make_solver
from modpack.robots.model import RobotModel
from modpack.runtime.plan import plan_teleop
from modpack.runtime.supervisor import Supervisor

pytestmark = pytest.mark.slow


def test_scripted_teleop_on_both_robots_drives_the_neck_and_streams_video():
    """`modpack teleop robot=rby1m modules=[arms,head] operator=scripted` and `robot=arx5
    modules=[arms,base,head]`."""
    from tests.conftest import free_port

    # one after the other: each run is five processes plus two emulated servo buses on this
    # machine's two cores
    for robot, modules in (("rby1m", "[arms,head]"), ("arx5", "[arms,base,head]")):
        # the phone page on loopback and a free port (its default is 0.0.0.0:8443)
        base = ["modules.base.host=127.0.0.1", f"modules.base.port={free_port()}"] if "base" in modules else []
        proc = subprocess.run(
            [sys.executable, "-m", "modpack.cli.main", "teleop", f"robot={robot}", f"modules={modules}",
             "operator=scripted", "duration=5", f"bus.listen=[tcp/127.0.0.1:{free_port()}]", "bus.ready_timeout=90",
             *base],
            capture_output=True, text=True, timeout=180,
        )
        out, err = proc.stdout, proc.stderr
        assert proc.returncode == 0, f"{robot}:\n{out}{err}"
        assert "stopped: duration reached" in out and "FAILED" not in out, out
        rows = {line.split("│")[1].strip(): line for line in out.splitlines() if line.startswith("│")}
        assert " head " in rows["cmd/neck"] and " bridge " in rows["cmd/neck"], out  # the head module drives the neck
        assert "head/target" in rows
        assert " arms " in rows["cmd/left_arm"] and " arms " in rows["cmd/right_arm"], out  # the leader arms drive the arms
        if robot == "arx5":
            assert " base " in rows["cmd/base"], out  # and the phone the base
        status = out[out.index("│ head"):out.index("└", out.index("│ head"))]
        assert "poses at" in status, out  # the module's client got the scripted headset's poses
        assert "video" in status and "frames" in status, out  # and streamed the head camera to it


def head_yaw(yaw: float) -> pin.SE3:
    return pin.SE3(Rotation.from_euler("z", yaw).as_matrix(), np.zeros(3))


def base_arrived(pose, target, tolerance: float = 0.02) -> bool:
    """Within 2 cm and 0.02 rad of (x, y, yaw); None (no state yet) is not there."""
    if pose is None:
        return False
    dyaw = math.remainder(pose[2] - target[2], math.tau)
    return math.hypot(pose[0] - target[0], pose[1] - target[1]) < tolerance and abs(dyaw) < tolerance


def test_decoupling_follow_and_hold_against_a_fake_headset(port):
    """arx5 (6-DoF neck, so translation counts too), bridge + head module in processes; this
    test plays the operator: it drives the base and streams head poses from a body that is
    where the base is (state/base), with the head still relative to it, then turning."""
    host = pick_loopback_address()
    cfg = compose(["robot=arx5", "modules=[head]", "operator=hardware", f"bus.listen=[tcp/127.0.0.1:{port}]",
                   f"modules.head.headset_ip={host}", "modules.head.stream_video=false", "bus.ready_timeout=60"])
    specs = plan_teleop(cfg)
    assert [s.name for s in specs] == ["bridge", "head"]
    model = RobotModel(cfg.robot)
    solver = make_solver(cfg, model)
    group = model.groups["neck"]
    T_b_c0 = solver.camera_pose(group.home)
    B = np.asarray(DEFAULT_BASIS)
    T_H_W = pin.SE3(Rotation.from_euler("z", 0.4).as_matrix(), np.array([2.0, -1.0, 0.3]))  # the headset's world
    # The operator's body is where the base is; this process learns that over the bus, and on
    # a loaded host its bus thread can be starved for a few hundred ms, and held at the last
    # sample the modelled head lags the body by the stall (a loaded run showed up to 60 mm of
    # error while walking with no pose held). A person's head does not lag their body, so the
    # model extrapolates the base's measured velocity.
    history = BaseHistory(max_extrapolation=1.0)
    head = {"yaw": 0.0}

    def operator_head(now: float):
        T_W_b = history.se3_at(now)
        if T_W_b is None:
            return None
        return headset_pose_for(T_W_b * T_b_c0 * head_yaw(head["yaw"]), B, T_H_W).homogeneous

    fake = FakeHeadset(host, operator_head, rate_hz=90.0).start()
    log: list[tuple[str, float, HeadTarget]] = []
    phase = {"name": "start"}
    bases: list[tuple[str, np.ndarray]] = []
    done = {}

    def drive() -> None:
        settings = BusSettings(robot="arx5", listen=["tcp/127.0.0.1:0"], connect=[f"tcp/127.0.0.1:{port}"])
        with Bus(settings, "test-operator") as bus:
            def on_base(m: BaseState) -> None:
                history.add(time.monotonic(), m.stamp, m.pose, m.velocity)
                bases.append((phase["name"], np.asarray(m.pose, float).copy()))

            bus.subscribe("state/base", BaseState, on_base)
            bus.subscribe(TARGET_STREAM, HeadTarget, lambda m: log.append((phase["name"], time.monotonic(), m)))
            cmd = bus.publisher("cmd/base", BaseCommand)
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline and not any(not m.holding for _, _, m in log):
                time.sleep(0.05)
            x, y, yaw = history.at(time.monotonic())

            def hold_for(seconds: float, name: str) -> None:
                phase["name"] = name
                end = time.monotonic() + seconds
                while time.monotonic() < end:
                    cmd.put(BaseCommand(x=x, y=y, yaw=yaw))
                    time.sleep(0.01)

            hold_for(1.0, "still")
            phase["name"] = "walk"  # forward 0.15 m/s while turning 0.3 rad/s, for 4 s
            t0 = time.monotonic()
            while (t := time.monotonic() - t0) < 4.0:
                heading = yaw + 0.3 * t
                dist = 0.15 * t
                # the arc's chord from the start pose: absolute targets, as the base module sends
                cmd.put(BaseCommand(x=x + dist * math.cos(yaw + 0.15 * t), y=y + dist * math.sin(yaw + 0.15 * t),
                                    yaw=heading))
                time.sleep(0.01)
            x, y, yaw = x + 0.6 * math.cos(yaw + 0.6), y + 0.6 * math.sin(yaw + 0.6), yaw + 1.2
            hold_for(1.5, "settle")
            # a loaded host's bridge runs its ticks late and the base moves in slow motion: the
            # settle goes on (head still) until the base is at the walk's end, 20 s at most
            end = time.monotonic() + 20.0
            while time.monotonic() < end and not base_arrived(history.at(time.monotonic()), (x, y, yaw)):
                cmd.put(BaseCommand(x=x, y=y, yaw=yaw))
                time.sleep(0.01)
            phase["name"] = "turn head"
            t0 = time.monotonic()
            while (t := time.monotonic() - t0) < 3.0:
                head["yaw"] = 0.3 * math.sin(2 * math.pi * t / 1.5)
                cmd.put(BaseCommand(x=x, y=y, yaw=yaw))
                time.sleep(0.01)
            head["yaw"] = 0.0
            hold_for(0.5, "rest")
            fake.pause()
            head["yaw"] = 0.2  # the operator turns while the stream is off, longer than
            hold_for(0.8, "stale")  # modules.head.reengage_after (0.5 s): a new reference, no jump
            fake.resume()
            hold_for(1.0, "resumed")
        done["ok"] = True

    driver = threading.Thread(target=drive, daemon=True)

    def tick(sup: Supervisor) -> None:
        if sup.phase == "running" and not driver.is_alive() and "started" not in done:
            done["started"] = True
            driver.start()
        if done.get("ok"):
            sup.request_stop("test done")

    try:
        report = Supervisor(cfg, specs, on_tick=tick).run(duration=90)
    finally:
        fake.stop()
    assert report.ok, report.failures
    assert done.get("ok"), "the test operator did not finish"

    def of(name):
        return [m for p, _, m in log if p == name]

    # the base did turn and translate
    walk_bases = [b for p, b in bases if p in ("walk", "settle")]
    assert abs(walk_bases[-1][2] - walk_bases[0][2]) > 0.8 and np.linalg.norm(walk_bases[-1][:2] - walk_bases[0][:2]) > 0.3

    # 1. base turning and translating, head still relative to the body: the neck stays still
    walk = of("walk") + of("settle")
    assert len(walk) > 30  # 5.5 s of a 60 Hz loop: the stream flows (an order of magnitude)
    pos_err = [np.linalg.norm(pose_from_xyz_rot6d(m.action).translation - T_b_c0.translation) for m in walk]
    rot_err = [angle_between(pose_from_xyz_rot6d(m.action).rotation, T_b_c0.rotation) for m in walk]
    holding = [m.pose_age for m in walk if m.holding]  # a pose over 100 ms late on a loaded machine: hold
    assert len(holding) < 0.5 * len(walk), f"{len(holding)} of {len(walk)} ticks held, pose ages {holding[:10]}"
    # Every pose pairs with the base at its arrival (the protocol carries no capture time), so
    # a pose that spent d in transit is off by the base's motion in d (0.15 m/s x 20 ms = 3 mm),
    # and how many poses a loaded machine delays is no property of the code: the typical tick
    # within the bound, and every tick far from what no decoupling gives (the base moved 0.6 m
    # and turned 1.2 rad under a still head).
    figures = (f"position p50 {np.median(pos_err) * 1e3:.2f} p99 {np.percentile(pos_err, 99) * 1e3:.2f} "
               f"max {max(pos_err) * 1e3:.2f} mm, rotation p50 {math.degrees(np.median(rot_err)):.3f} "
               f"p99 {math.degrees(np.percentile(rot_err, 99)):.3f} max {math.degrees(max(rot_err)):.3f} deg")
    print("decoupling with processes:", figures)
    assert np.median(pos_err) < 0.005 and np.median(rot_err) < math.radians(0.5), figures
    assert max(pos_err) < 0.06 and max(rot_err) < math.radians(6.0), figures

    # 2. body still, head turning: the neck follows (the camera's yaw spans the head's +-0.3 rad)
    turn = of("turn head")
    yaws = [Rotation.from_matrix(T_b_c0.rotation.T @ pose_from_xyz_rot6d(m.action).rotation).as_euler("ZYX")[0] for m in turn]
    span = (round(min(yaws), 3), round(max(yaws), 3))
    assert abs(span[0] + 0.3) < 0.03 and abs(span[1] - 0.3) < 0.03, span
    followed = [m for m in turn if not m.holding]
    assert len(followed) > 0.5 * len(turn)  # most ticks follow (a loaded machine delays some poses: hold)
    assert all(m.position_error < 0.001 and m.rotation_error < math.radians(0.5) for m in followed)

    # 3. stale stream (0.8 s, over reengage_after): the neck holds; the fresh stream
    # re-engages where the neck is, although the head turned meanwhile
    stale = [m for m in of("stale") if m.holding]
    assert len(stale) >= 5  # 0.8 s without poses at 60 Hz: the neck holds (a few ticks show it)
    held = stale[-1].position
    assert all(np.allclose(m.position, held) for m in stale[len(stale) // 2:])
    resumed = [m for m in of("resumed") if not m.holding]
    assert resumed and np.allclose(resumed[0].position, held, atol=2e-3)
    assert fake.streams_opened == 1  # one stream throughout: a pause is not a reconnect


def test_a_sigterm_to_the_whole_process_group_stops_the_run_in_its_budget(port, tmp_path):
    """`timeout 600 modpack teleop ...`, or a service manager, sends SIGTERM to every process of
    the group, the scripted headset's child too. That child died in its stop Event's wait, and
    the module's set() of that Event then waited for it forever: "head: did not stop within 5 s
    and was killed". The child now leaves SIGTERM to its module, which stops it over a pipe."""
    log = tmp_path / "out.txt"
    with open(log, "w") as out:
        proc = subprocess.Popen([sys.executable, "-m", "modpack.cli.main", "teleop", "robot=arx5", "modules=[head]",
                                 "operator=scripted", "duration=300", "dashboard=false", "bus.ready_timeout=120",
                                 f"bus.listen=[tcp/127.0.0.1:{port}]"],
                                stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
    targets: list[HeadTarget] = []
    try:
        settings = BusSettings(robot="arx5", listen=["tcp/127.0.0.1:0"], connect=[f"tcp/127.0.0.1:{port}"])
        with Bus(settings, "test-watch") as bus:
            bus.subscribe(TARGET_STREAM, HeadTarget, targets.append)
            deadline = time.monotonic() + 180
            while len(targets) < 30 and proc.poll() is None and time.monotonic() < deadline:
                time.sleep(0.1)  # the headset streams: its child is in its loop
        assert len(targets) >= 30, log.read_text()[-3000:]
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=90)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    text = log.read_text()
    assert "stopped: SIGTERM" in text and "did not stop" not in text, text[-3000:]
