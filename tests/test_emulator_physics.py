"""Issue 17: the leader emulator's physics and servo modes against independent references.

- joint stops act as constraints (checked against MuJoCo on the same leader.urdf, with the
  same friction, armature and joint limits);
- position control (Operating Mode 3, 4, 5) and PWM (16) move the arm;
- Return Delay Time is waited before each status packet;
- the emulator holds only the pty's master side (the port looks like a free adapter).
"""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

from modpack.leader import dxl
from modpack.leader.dxl import load_motors
from modpack.leader.emulator.physics import SERVO_FRICTION, ArmBody
from modpack.paths import leader_arms_dir

ARX = leader_arms_dir() / "arx5_6dof"
DT = 0.002


@pytest.fixture(scope="module")
def motors():
    return load_motors(ARX)


def _limits(motors):
    return [j.lower for j in motors.joints], [j.upper for j in motors.joints]


def _emulated_fall(motors, q0, seconds=0.5):
    lo, hi = _limits(motors)
    body = ArmBody.from_urdf(motors.urdf, [j.servo for j in motors.joints], q0=q0, lower=lo, upper=hi)
    out = []
    for _ in range(int(round(seconds / DT))):
        body.step(np.zeros(body.model.nv), DT)
        out.append(body.q.copy())
    return np.array(out)


def _mujoco_fall(motors, q0, seconds=0.5, substeps=4):
    """The same torque-off fall in MuJoCo: leader.urdf with the emulator's friction (frictionloss,
    damping), armature and joint limits; the stops are MuJoCo's own limit constraints."""
    mujoco = pytest.importorskip("mujoco")
    spec = mujoco.MjSpec.from_file(str(motors.urdf))
    lo, hi = _limits(motors)
    assert [j.name for j in spec.joints] == [j.name for j in motors.joints]
    for i, joint in enumerate(spec.joints):
        coulomb, viscous, armature = SERVO_FRICTION[motors.joints[i].servo]
        joint.frictionloss = coulomb
        joint.damping = [viscous, 0, 0]
        joint.armature = armature
        joint.range = [lo[i], hi[i]]
        joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
    model = spec.compile()
    model.opt.timestep = DT / substeps
    model.opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    data = mujoco.MjData(model)
    data.qpos[:] = q0
    out = []
    for _ in range(int(round(seconds / DT))):
        for _ in range(substeps):
            mujoco.mj_step(model, data)
        out.append(data.qpos.copy())
    return np.array(out)


@pytest.mark.parametrize("q0, joint, end", [
    # torque off at q = 0: joints 2 and 3 rest on their lower stops, joint 4 (0.27 N m of
    # gravity against 0.05 N m of friction) drops onto its stop at -pi/2
    ([0.0, 0.0, 0.0, 0.0, 0.0, 0.0], 3, -1.5708),
    # joint 2 on its upper stop, joint 3 at 3.14 folds down
    ([0.0, 3.14, 3.14, 0.0, 0.0, 0.0], 2, 1.05),
])
def test_a_joint_on_its_stop_does_not_hold_its_neighbours(motors, q0, joint, end):
    ours, ref = _emulated_fall(motors, q0), _mujoco_fall(motors, q0)
    # the joints that rest on their stops stay there, in both
    resting = [i for i in (1, 2) if i != joint]
    assert np.abs(ours[:, resting] - np.asarray(q0)[resting]).max() < 0.05
    # the falling joint follows the rigid-body fall within a few degrees all the way
    err = np.abs(ours[:, joint] - ref[:, joint])
    assert err.max() < 0.1, f"joint {joint + 1}: {err.max():.3f} rad from MuJoCo's fall"
    assert abs(ours[-1, joint] - end) < 0.15, f"joint {joint + 1} at {ours[-1, joint]:.3f} after 0.5 s"
    # and nothing else moves much (the wrist's passive joints see no gravity at q = 0)
    assert np.abs(ours[:, [0, 4, 5]]).max() < 0.02


# ---------------------------------------------------------------- operating modes

REST = [0.0, 0.0, 0.0, -1.5708, 0.0, 0.0]  # folded onto the stops: nothing falls


def _position_mode_arm(motors, mode, joints, q0, move_joint, delta):
    from modpack.leader.emulator.bus import EmulatedArm

    arm = EmulatedArm(motors, q0=q0)
    arm.advance(DT)
    for i in joints:
        servo = arm.joint_servos[i]
        assert servo.write(dxl.OPERATING_MODE[0], bytes([mode])) == 0
        assert servo.write(dxl.TORQUE_ENABLE[0], b"\x01") == 0
        goal = servo._get(dxl.PRESENT_POSITION, signed=True) + (round(delta / dxl.POSITION_UNIT) if i == move_joint else 0)
        assert servo.write(dxl.GOAL_POSITION[0], int(goal).to_bytes(4, "little", signed=True)) == 0
    return arm


def _run(arm, seconds):
    t, out = arm.t, []
    for _ in range(int(round(seconds / DT))):
        t += DT
        arm.advance(t)
        out.append(arm.body.q.copy())
    return np.array(out)


@pytest.mark.parametrize("mode", [3, 4, 5])
def test_position_modes_move_the_joint_to_its_goal(motors, mode):
    """Torque on in a position mode, Goal Position 0.5 rad past where the joint is: it gets
    there (within the friction's dead band of the factory P gain) in a few seconds."""
    arm = _position_mode_arm(motors, mode, [0], REST, 0, 0.5)
    q = _run(arm, 3.0)
    assert abs(q[-1, 0] - 0.5) < 0.05, f"mode {mode}: joint 1 at {q[-1, 0]:.3f} rad, goal 0.5"
    assert np.abs(q[-500:, 0] - q[-1, 0]).max() < 0.01  # and stays there
    # Present Current reports what the servo drives, within Current Limit
    present = arm.joint_servos[0]._get(dxl.PRESENT_CURRENT, signed=True)
    assert abs(present) <= arm.joint_servos[0]._get(dxl.CURRENT_LIMIT)


def test_a_whole_arm_in_position_mode_holds_and_moves_under_gravity(motors):
    q0 = [0.0, 0.6, 0.6, 0.0, 0.0, 0.0]
    arm = _position_mode_arm(motors, 4, range(6), q0, 2, 0.5)
    q = _run(arm, 3.0)
    assert abs(q[-1, 2] - 1.1) < 0.05, f"joint 3 at {q[-1, 2]:.3f} rad, goal 1.1"
    assert np.abs(q[-1, [0, 1]] - np.asarray(q0)[[0, 1]]).max() < 0.05  # the others hold their goals


def test_current_limit_bounds_the_position_loop(motors):
    """Current Limit caps what the position PID drives: 20 mA cannot turn joint 1 past its friction."""
    from modpack.leader.emulator.bus import EmulatedArm

    arm = EmulatedArm(motors, q0=REST)
    servo = arm.joint_servos[0]
    assert servo.write(dxl.CURRENT_LIMIT[0], (20).to_bytes(2, "little")) == 0
    assert servo.write(dxl.OPERATING_MODE[0], b"\x03") == 0
    assert servo.write(dxl.TORQUE_ENABLE[0], b"\x01") == 0
    assert servo.write(dxl.GOAL_POSITION[0], round(0.5 / dxl.POSITION_UNIT).to_bytes(4, "little", signed=True)) == 0
    q = _run(arm, 1.0)
    assert abs(q[-1, 0]) < 0.01


def test_pwm_mode_turns_the_joint_at_a_speed_set_by_goal_pwm(motors):
    from modpack.leader.emulator.bus import EmulatedArm
    from modpack.leader.emulator.modes import GOAL_PWM, PWM_FULL

    arm = EmulatedArm(motors, q0=REST)
    arm.advance(DT)
    servo = arm.joint_servos[0]
    assert servo.write(dxl.OPERATING_MODE[0], bytes([16])) == 0
    assert servo.write(dxl.TORQUE_ENABLE[0], b"\x01") == 0
    assert servo.write(GOAL_PWM[0], (PWM_FULL // 2).to_bytes(2, "little", signed=True)) == 0
    q = _run(arm, 0.5)
    speed = (q[-1, 0] - q[-51, 0]) / 0.1
    noload = 103 * 2 * np.pi / 60  # XL330-M288 at 5 V
    # half duty: about half the no-load speed, less what friction takes
    assert 0.2 * noload < speed < 0.55 * noload, f"{speed:.2f} rad/s"


# ---------------------------------------------------------------- the process: Return Delay Time, the pty

@pytest.fixture(scope="module")
def emulator_process():
    from modpack.leader.emulator.process import EmulatorOptions, EmulatorProcess

    with EmulatorProcess(EmulatorOptions(leader=str(ARX), arms=["left_arm"], q0={"left_arm": REST})) as emu:
        yield emu


class _Port:
    """A bare client on the pty: raw mode, one packet out, the answer's bytes in."""

    def __init__(self, path):
        import termios
        import tty

        self.fd = os.open(path, os.O_RDWR | os.O_NOCTTY)
        tty.setraw(self.fd, termios.TCSANOW)

    def transact(self, packet: bytes, answer_bytes: int, timeout: float = 0.5) -> tuple[float, bytes]:
        import select

        got = b""
        start = time.perf_counter()
        os.write(self.fd, packet)
        while len(got) < answer_bytes:
            left = timeout - (time.perf_counter() - start)
            if left <= 0 or not select.select([self.fd], [], [], left)[0]:
                break
            got += os.read(self.fd, 4096)
        return time.perf_counter() - start, got

    def close(self):
        os.close(self.fd)


def _ping_times(path, ids=(1,), n=15):
    """Round trips (s) of n pings to each of `ids`, interleaved: {id: [s, ...]}."""
    from modpack.leader.emulator import protocol as p

    port = _Port(path)
    try:
        times = {dxl_id: [] for dxl_id in ids}
        for _ in range(n):
            for dxl_id in ids:
                dt, got = port.transact(p.build_packet(dxl_id, p.PING, b""), 14)
                assert len(got) == 14, got
                times[dxl_id].append(dt)
                time.sleep(0.003)
        return times
    finally:
        port.close()


def test_return_delay_time_is_waited_before_each_status_packet(emulator_process):
    from modpack.leader.emulator import protocol as p

    emulator_process.reset()
    path = emulator_process.ports["left_arm"]
    port = _Port(path)
    try:
        # a sync read of the seven servos at the factory's Return Delay Time (250: 500 us each):
        # each waits its delay after the one before
        ids = bytes(range(1, 8))
        dt, got = port.transact(p.build_packet(p.BROADCAST_ID, p.SYNC_READ, bytes([132, 0, 4, 0]) + ids), 7 * 15)
        assert len(got) == 7 * 15
        assert dt >= 7 * 0.0005, f"sync read of 7 servos in {dt * 1e3:.2f} ms"
        # servo 2 set to answer at once, servo 1 left as shipped
        _, got = port.transact(p.build_packet(2, p.WRITE, bytes([dxl.RETURN_DELAY[0], 0, 0])), 11)
        assert len(got) == 11 and got[8] == 0, got
    finally:
        port.close()
    times = _ping_times(path, ids=(1, 2), n=25)  # interleaved: the machine's load weighs on both alike
    assert min(times[1]) >= 0.0005, f"ping round trip {min(times[1]) * 1e3:.2f} ms with a 500 us return delay"
    # medians, not minima: a stretch in which every ping waits for the CPU (another process on
    # the machine) lifts the quick ones' minimum by 0.3-0.4 ms (0.58 against 0.76 ms once)
    factory, quick = np.median(times[1]), np.median(times[2])
    assert quick < factory - 0.0003, f"ping round trip {quick * 1e3:.2f} ms with no return delay, {factory * 1e3:.2f} with 500 us"
    emulator_process.reset()


def _holders(path):
    """Pids with a file descriptor open on `path`."""
    real = os.path.realpath(path)
    out = set()
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            fds = os.listdir(f"/proc/{pid}/fd")
        except OSError:
            continue
        for fd in fds:
            try:
                if os.readlink(f"/proc/{pid}/fd/{fd}") == real:
                    out.add(int(pid))
            except OSError:
                pass
    return out


def test_the_port_looks_free_and_serves_each_client_session(emulator_process):
    emulator_process.reset()
    path = emulator_process.ports["left_arm"]
    assert _holders(path) == set(), "the emulator holds the client side of its pty open"
    for _ in range(3):  # open, ping, close; again: the emulator keeps serving
        assert len(_ping_times(path, n=3)[1]) == 3
        assert _holders(path) == set()
    assert emulator_process.alive()


# ---------------------------------------------------------------- the scripted hand

HELD = [0.0, 0.8, 0.8, 0.0, 0.0, 0.0]  # off the stops: the hand's grip is all that holds it


@pytest.mark.parametrize("waits", [True, False])
def test_a_waiting_hand_holds_the_leader_until_told_to_start(motors, waits):
    """operator=scripted on emulated leaders: the hand holds the arm where it started until
    the arms module tracks (`start_hand`), as an operator waits for the robot to engage.
    A sweep that began with the emulator had moved a leader 0.45 rad by the time a slow
    start-up engaged (limit 0.35 rad), and the run was refused."""
    from modpack.leader.emulator.bus import EmulatedArm, HandScript

    arm = EmulatedArm(motors, q0=HELD, script=HandScript(enabled=True, amplitude=0.25, period=4.0,
                                                          wait_for_start=waits))
    arm.body.hand.stiffness = 400.0
    q = _run(arm, 3.0)
    moved_before = np.abs(np.asarray(q) - HELD).max()
    if not waits:
        assert moved_before > 0.1  # the sweep runs from the start: what the waiting hand holds back
        return
    assert moved_before < 0.05, moved_before
    arm.start_hand()
    q = _run(arm, 3.0)
    assert np.abs(np.asarray(q) - HELD).max() > 0.1  # and it sweeps once started
