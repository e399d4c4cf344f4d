"""The expert operator: the cloth plan in an ideal world (the follower goes where the hands
hold the leaders, the base where the operator walks it), the devices' side of following it
(leader hand, scripted phone, scripted headset), and the plan that picks it.

The plan tests are kinematic and fast; the last test runs one seeded cloth episode through
the whole stack and checks the task's own success label."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest
import zarr

from modpack.bus.messages import BaseCommand, JointCommand, PoseTarget
from modpack.config import compose
from modpack.modules.head.fake_headset import FollowedHead, followed_target
from modpack.modules.head.mapping import HeadMapping, base_pose, se3
from modpack.operators import expert_plan
from modpack.operators.expert_plan import Observation, Walker
from modpack.robots.model import RobotModel
from modpack.runtime.plan import EXPERT_OPERATOR_TARGET, SCRIPTED_OPERATOR_TARGET, plan_teleop
from modpack.tasks import cloth_expert
from modpack.tasks.cloth_expert import ClothExpert
from tests.conftest import free_port

CFG = ["robot=arx5", "robot.bridge.backend=mujoco", "task=cloth", "operator=scripted"]
FOVY = np.radians(60.0)  # the head camera's vertical field of view (scene.py)
ASPECT = 640 / 480


def _cloth(x=0.87, y=-0.2, yaw=0.2) -> np.ndarray:
    return np.array([x, y, 0.738, np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)])


def _run(plan: ClothExpert, objects: dict, base=(0.0, 0.0, 0.0), until: str = "done", dt: float = 0.02):
    """Step the plan in an ideal world; returns {step name: (observation, targets) at its start}."""
    model = plan.model
    joints = {g: model.groups[g].home.copy() for g in model.groups}
    base = np.asarray(base, float)
    seen = {}
    obs = Observation(0.0, 1, objects, joints, {g: 0.044 for g in plan.arms}, base.copy(), np.zeros(3))
    plan.start(obs)
    t, targets = 0.0, plan.targets(0.0, base)
    while t < 120.0 and not plan.failed:
        obs = Observation(t, 1, objects, joints, {g: w for g, (_, w) in targets.hands.items()}, base.copy(), np.zeros(3))
        targets = plan.step(obs)
        if plan.phase not in seen:
            seen[plan.phase] = (obs, targets)
        if plan.phase == until:
            break
        for g, (q, _) in targets.hands.items():
            joints[g] = q.copy()
        joints[plan.head_group] = plan.neck.at(t)
        base = targets.walk.copy()  # the base is where the operator walks it
        t += dt
    assert not plan.failed, plan.failed
    return seen


@pytest.fixture(scope="module")
def cfg():
    return compose(CFG + ["modules=[arms,base,head]"])


@pytest.fixture(scope="module")
def model(cfg):
    return RobotModel(cfg.robot)


def _world(base, T_b: pin.SE3) -> pin.SE3:
    return base_pose(*base) * T_b


@pytest.mark.parametrize("cloth", [_cloth(), _cloth(0.82, -0.3, -0.4), _cloth(0.92, -0.12, 0.4)])
def test_the_planned_grasp_reaches_the_fold_by_fk(cfg, model, cloth):
    plan = ClothExpert(cfg, model)
    seen = _run(plan, {"cloth": cloth, "basket": np.array([-0.1, 1.15, 0, 1, 0, 0, 0])}, until="closing the gripper")
    obs, targets = seen["closing the gripper"]
    q, _ = targets.hands[plan.active]
    tip = _world(obs.base, plan.ik[plan.active].fk(q))
    want = cloth[:3] - [0, 0, cloth_expert.GRASP_BELOW]
    assert np.linalg.norm(tip.translation - want) < 0.01, (tip.translation, want)
    assert tip.rotation[:, 0] @ [0, 0, -1] > 0.99  # the tool points down
    across = tip.rotation[:, 1]  # the fingers close along the fold's own x (its narrow side)
    fold_x = np.array([np.cos(2 * np.arctan2(cloth[6], cloth[3])), np.sin(2 * np.arctan2(cloth[6], cloth[3])), 0])
    assert abs(across @ fold_x) > 0.99
    assert plan.active == "right_arm"  # the cloth lies in front of the right arm


def _in_view(camera: pin.SE3, point) -> bool:
    """Whether a world point is inside the head camera's image (it looks along its x, z up)."""
    p = camera.actInv(np.asarray(point, float))
    if p[0] <= 0:
        return False
    horizontal, vertical = np.arctan2(p[1], p[0]), np.arctan2(p[2], p[0])
    half_v = FOVY / 2
    half_h = np.arctan(np.tan(half_v) * ASPECT)
    return abs(horizontal) < half_h and abs(vertical) < half_v


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_the_head_turn_brings_the_basket_into_view(cfg, model, side):
    basket = np.array([-0.1, side * 1.15, 0.1, 1, 0, 0, 0])  # (its walls' middle)
    plan = ClothExpert(cfg, model)
    seen = _run(plan, {"cloth": _cloth(), "basket": basket}, until="backing off the counter")
    start_obs, start = seen["engaging"]
    assert not _in_view(_world(start_obs.base, start.head), basket[:3]), "the basket starts outside the view"
    obs, looked = seen["backing off the counter"]  # the look has ended: the head is turned
    assert _in_view(_world(obs.base, looked.head), basket[:3])


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_the_plan_drops_the_cloth_over_the_basket(cfg, model, side):
    basket = np.array([-0.1, side * 1.15, 0, 1, 0, 0, 0])
    plan = ClothExpert(cfg, model)
    seen = _run(plan, {"cloth": _cloth(), "basket": basket}, until="letting go")
    obs, targets = seen["letting go"]
    q, _ = targets.hands[plan.active]
    tip = _world(obs.base, plan.ik[plan.active].fk(q)).translation
    inner = 0.22  # ClothParams.basket_inner
    assert np.all(np.abs(tip[:2] - basket[:2]) < inner - 0.05), (tip, basket)
    assert 0.3 < tip[2] < 0.8
    # the chassis (a 0.5 m square about the base's centre) stays clear of the basket's walls
    base_to_basket = np.linalg.norm(basket[:2] - obs.base[:2])
    assert base_to_basket > 0.25 * np.sqrt(2) + 0.235 - 0.02


def test_the_walk_gets_there_through_a_turned_and_shifted_mapping():
    """The base module references the operator again after a stale pose: the base then moves
    by the operator's steps turned and shifted. The closed-loop walk still brings it there."""
    walker = Walker([0, 0, 0], gain=0.8, speed=0.3, turn=0.8)
    rho, offset = 0.4, np.array([0.3, -0.2])
    base = np.zeros(3)
    walker.point = np.array([0.0, 0.0, -rho])  # the walk heading less the base's is the mapping's turn
    walker.goal = np.array([0.4, 0.1, 0.0])
    for k in range(3000):
        w = walker.update(k * 0.02, base)
        c, s = np.cos(rho), np.sin(rho)
        target = np.array([c * w[0] - s * w[1] + offset[0], s * w[0] + c * w[1] + offset[1], w[2] + rho])
        base = base + 0.1 * (target - base)  # a base that lags its target
    assert np.linalg.norm(base[:2] - walker.goal[:2]) < 0.01 and abs(base[2]) < 0.01


def _turn_on_a_slowed_world(factor: float, on_world_clock: bool, wall_s: float = 40.0) -> tuple[float, float]:
    """The walk turning a base that runs at `factor` of real time (a simulation on a loaded
    host): the base's yaw tracks the walk point 0.2 s (its time) late through a stiff servo,
    as the bridge's limiter and the simulation's feed-forward make it. Returns the largest
    yaw rate (rad/s) and yaw error (rad) over the last 10 s."""
    walker = Walker([0, 0, 0], gain=0.8, speed=0.3, turn=0.8)
    walker.goal = np.array([0.0, 0.0, 0.3])
    dt, wn, delay = 0.02, 40.0, 0.2  # s of wall time a tick; rad/s, the servo's; s, the world's
    yaw = rate = world = 0.0
    sent, tail = [], []
    for k in range(int(wall_s / dt)):
        world += dt * factor
        point = walker.update(world if on_world_clock else k * dt, np.array([0, 0, yaw]), np.array([0, 0, rate]))
        sent.append(point[2])
        target = sent[max(0, len(sent) - 1 - int(round(delay / (dt * factor))))]
        substeps = max(1, int(dt * factor / 1e-3))
        for _ in range(substeps):
            h = dt * factor / substeps
            rate += (wn * wn * (target - yaw) - 2 * wn * rate) * h
            yaw += rate * h
        if k * dt > wall_s - 10:
            tail.append((abs(rate), abs(yaw - 0.3)))
    return tuple(np.max(tail, axis=0))


def test_the_walk_settles_a_base_that_runs_slower_than_real_time():
    """On the world's clock the walk's velocity feedback keeps its gain (0.4) whatever the
    simulation's pace; on the wall clock a world at a quarter of real time swings it (the
    cloth expert's back-off never came to rest on a loaded host: issue 16)."""
    assert max(_turn_on_a_slowed_world(1.0, on_world_clock=True)) < 1e-3
    rate, error = _turn_on_a_slowed_world(0.25, on_world_clock=True)
    assert rate < 0.01 and error < 0.01
    rate, error = _turn_on_a_slowed_world(0.25, on_world_clock=False)
    assert rate > 1.0  # (the same loop on the wall clock: the model shows what the clock is for)


def test_the_plan_walks_on_the_worlds_clock(cfg, model):
    """The observation's world time, not its wall time, paces the walk."""
    moved = {}
    for pace in (1.0, 0.25):
        plan = ClothExpert(cfg, model)
        joints = {g: model.groups[g].home.copy() for g in model.groups}
        obs = Observation(0.0, 1, {}, joints, {g: 0.044 for g in plan.arms}, np.zeros(3), np.zeros(3), world=0.0)
        plan.start(obs, hold=True)
        plan.walk.goal = np.array([0.5, 0.0, 0.0])
        for k in range(1, 51):  # 1 s of wall time, the base standing
            t = 0.02 * k
            targets = plan.step(Observation(t, 1, {}, joints, obs.grippers, np.zeros(3), np.zeros(3), world=t * pace))
        moved[pace] = float(np.hypot(*targets.walk[:2]))
    assert moved[0.25] == pytest.approx(moved[1.0] / 4, rel=0.05)


def test_a_step_gives_up_after_its_timeout_of_the_worlds_time(cfg, model):
    """A walk in a world at a quarter of real time waits four times its timeout on the wall
    clock before it gives up (the world's time runs it); in real time, the timeout after the
    step's own moves."""
    gave_up = {}
    for pace in (1.0, 0.25):
        plan = ClothExpert(cfg, model)
        joints = {g: model.groups[g].home.copy() for g in model.groups}
        grips = {g: 0.044 for g in plan.arms}
        plan.start(Observation(0.0, 1, {}, joints, grips, np.zeros(3), np.zeros(3), world=0.0))
        plan.index, plan.active = [s.name for s in plan.steps].index("backing off the counter"), "right_arm"
        plan._begin(Observation(0.0, 1, {}, joints, grips, np.zeros(3), np.zeros(3), world=0.0))
        t = 0.0
        while not plan.failed and t < 300:
            t += 0.1  # the base never moves: the step cannot end
            plan.step(Observation(t, 1, {}, joints, grips, np.zeros(3), np.zeros(3), world=t * pace))
        gave_up[pace] = t
    timeout = next(s.timeout for s in plan.steps if s.name == "backing off the counter")
    assert timeout < gave_up[1.0] < timeout + 5.0
    assert gave_up[0.25] == pytest.approx(timeout / 0.25, abs=0.2)
    assert "of the world's time" in plan.failed


def test_the_scripted_devices_follow_the_expert():
    from modpack.leader.emulator.process import _attach_hand
    from modpack.modules.base.scripted_phone import ScriptedPhone

    class Latest:
        def __init__(self, msg):
            self.msg = msg

        def latest(self, stream):
            return self.msg

    # the leader hand: follower joints back to leader joints, the gripper opening to a squeeze
    class Arm:
        class body:
            q = np.zeros(3)

    arm = Arm()
    spec = {"stream": "s", "sign": [1, -1, 1], "offset": [0.0, 0.1, 0.0], "gripper": [0.0, 0.08, 0.6]}
    _attach_hand(arm, Latest(None), spec)
    assert np.allclose(arm.follow()[0], 0) and arm.follow()[1] == 0  # before the first target: held where it is
    _attach_hand(arm, Latest(JointCommand(position=np.array([0.5, 0.3, -0.2]), gripper=np.array([0.02]))), spec)
    q, squeeze = arm.follow()
    assert np.allclose(q, [0.5, -0.2, -0.2]) and squeeze == pytest.approx(0.45)

    # the phone: the walk start moved by the expert's target relative to its first one
    phone = ScriptedPhone.__new__(ScriptedPhone)
    phone.spec = {"start_pose": [0.2, -0.1, 0.6], "follow": {"stream": "w"}}
    phone._first, phone.follow = None, Latest(BaseCommand(x=1.0, y=2.0, yaw=0.5))
    assert np.allclose(phone.followed().p[:2], [0.2, -0.1])
    phone.follow = Latest(BaseCommand(x=1.0 + np.cos(0.5), y=2.0 + np.sin(0.5), yaw=0.5))  # 1 m straight ahead
    p = phone.followed().p
    assert np.allclose(p[:2], [0.2 + np.cos(0.6), -0.1 + np.sin(0.6)])


def test_the_headset_pose_asks_the_neck_for_the_experts_camera_pose(model):
    basis = np.array([[0.0, 1, 0], [-1, 0, 0], [0, 0, 1]])
    T_b_c0 = model.ee_pose("neck")
    body = (0.3, -0.2, 0.4)
    want = pin.SE3(pin.rpy.rpyToMatrix(0, 0.5, 1.2), T_b_c0.translation + [0.02, 0.01, -0.03])
    wxyz = pin.Quaternion(want.rotation).coeffs()  # x, y, z, w
    target = followed_target(type("F", (), {"latest": lambda self, s: PoseTarget(
        position=want.translation, quaternion=np.array([wxyz[3], wxyz[0], wxyz[1], wxyz[2]]))})(), "h")
    start = FollowedHead(basis, T_b_c0.homogeneous, lambda: body, lambda: None)
    head = FollowedHead(basis, T_b_c0.homogeneous, lambda: body, target)
    mapping = HeadMapping(basis)
    mapping.engage(se3(start(0.0)), base_pose(*body), T_b_c0)  # the neck at home at engage
    got = mapping.neck(se3(head(0.0)), base_pose(*body))
    assert np.allclose(got.homogeneous, want.homogeneous, atol=1e-6)


def _hold_through_a_reset(cfg, model, look: np.ndarray, late: float, speed: float, seconds: float, gaps: bool = False):
    """The devices' hold after a reset, with the real head pipeline in a kinematic world: the
    expert's head target -> the scripted headset's pose -> tracking jumps -> the head module's
    controller -> a neck that moves towards its command at `speed` rad/s at most (a slowed
    world lags it). The last episode ends with the neck at `look` (from home); the reset puts
    the follower home, and the head module, `late` s late (a loaded host), goes on sending
    the last episode's command meanwhile, which the follower obeys. `gaps`: the headset's
    stream stops for 0.7 s in every 2 s after the reset (longer than head.reengage_after: the
    module holds, then pairs the headset with the neck where it is measured). Returns (the
    plan, the neck's last command)."""
    from modpack.modules.head.controller import HeadController
    from modpack.modules.head.head_jump import HeadJumps
    from modpack.modules.head.headset import HeadPose
    from modpack.modules.head.neck_solvers import make_solver

    head_cfg, group = cfg.modules.head, model.groups[cfg.robot.head_group]
    solver = make_solver(cfg, model)
    controller = HeadController(solver, HeadMapping(head_cfg.basis), float(head_cfg.timeout), group.max_acceleration,
                                reengage_after=float(head_cfg.reengage_after))
    jumps = HeadJumps(float(head_cfg.max_head_speed), float(head_cfg.max_head_turn_rate), longest_dt=float(head_cfg.timeout))
    target = {"T": None}
    headset = FollowedHead(np.asarray(head_cfg.basis, float), solver.camera_pose(group.home).homogeneous,
                           lambda: (0.0, 0.0, 0.0), lambda: target["T"])
    plan = ClothExpert(cfg, model)
    joints = {g: model.groups[g].home.copy() for g in model.groups}
    grips = {g: 0.044 for g in plan.arms}
    neck, velocity, command, t, dt = group.home.copy(), np.zeros(len(group.home)), None, 0.0, 1 / 90
    reset_at, seen, arrival = 8.0, None, 0.0  # (seen: the newest headset pose the module has)
    while t < reset_at + seconds:
        seed = 1 if t < reset_at else 2
        joints[cfg.robot.head_group] = neck.copy()
        obs = Observation(t, seed, {}, dict(joints), grips, np.zeros(3), np.zeros(3), head_command=command)
        if plan.__dict__.get("_seed") != seed:
            plan._seed = seed
            if seed == 2:
                neck = group.home.copy()  # the reset puts the follower home
            plan.start(obs, hold=True)
            if seed == 1:  # this hold stands for the last episode, which ends looking at `look`
                plan.move_neck(obs, group.home + look, 2.0)
                plan.recentres = expert_plan.RECENTRE_TRIES  # (no recentre in it)
        targets = plan.step(obs)
        target["T"] = targets.head.homogeneous
        if seed == 2 and t < reset_at + late:
            arrival = t  # the module still follows the last episode's head pose
        elif not (gaps and seed == 2 and (t - reset_at) % 2.0 > 1.3):
            seen, arrival = headset(t), t
            jumps.jumped(seen, t)
            if seed == 2 and controller.__dict__.get("_reset") is None:
                controller._reset = True
                controller.rereference()  # the odometry jump, as late
        cmd = controller.step(t, HeadPose(seen, arrival, int(t / dt) + 1, jumps.count), base_pose(0, 0, 0), neck, velocity)
        command = cmd.q.copy()
        step = np.clip(cmd.q - neck, -speed * dt, speed * dt)  # the follower goes where it is commanded
        neck, velocity = neck + step, step / dt
        t += dt
    return plan, command


def test_after_a_reset_the_expert_brings_a_neck_the_late_head_module_paired_off_home_back_home(cfg, model):
    """A CI run's second episode began with the neck 0.9 rad from home: the head module had
    re-referenced after the reset with the follower already swung back towards the last
    episode's commands, and the neck stayed there. The expert re-pairs the head with the neck
    (two tracking jumps) and turns it home, and the hold then ends; also in a slowed world
    where the follower lags its command by seconds and the headset's stream has gaps after
    which the module pairs it with that lagging neck (a loaded run's recentres each ended
    0.2 rad off home until the turn home waited for the follower)."""
    from modpack.recording.reset_settle import NECK_HOME_TOLERANCE

    home = model.groups[cfg.robot.head_group].home
    look = np.array([-0.42, -0.08, 0.02, -0.9, 0.75, 0.59])[:len(home)]
    for speed, seconds, gaps in ((5.0, 12.0, False), (0.2, 60.0, True)):
        plan, command = _hold_through_a_reset(cfg, model, look, late=1.0, speed=speed, seconds=seconds, gaps=gaps)
        assert np.max(np.abs(command - home)) < NECK_HOME_TOLERANCE / 2, \
            f"at {speed} rad/s the neck is commanded {np.round(command, 3)}, home is {home}"
        assert plan.recentres == 1, f"{plan.recentres} recentres"  # one, paired right
        assert not plan.moving(1e9)
    # without a late module nothing is recentred
    plan, command = _hold_through_a_reset(cfg, model, look, late=0.0, speed=5.0, seconds=4.0)
    assert plan.recentres == 0 and np.max(np.abs(command - home)) < 1e-3


def test_the_plan_runs_the_expert_only_with_its_devices_in_a_simulated_task(hermetic_home):
    specs = plan_teleop(compose(CFG + ["modules=[arms,base,head]"]))
    by_name = {s.name: s for s in specs}
    assert by_name["operator"].target == EXPERT_OPERATOR_TARGET
    assert by_name["operator"].options["plan"] == "modpack.tasks.cloth_expert:ClothExpert"
    assert all(by_name[m].options.get("expert") for m in ("arms", "base", "head"))
    for overrides in (["modules=[head]"], ["modules=[arms,base,head]", "operator.scripted.expert=false"],
                      ["modules=[arms,base,head]", "robot.bridge.backend=sim_kinematic"]):
        specs = plan_teleop(compose(CFG + overrides))
        operator = next(s for s in specs if s.name == "operator")
        assert operator.target == SCRIPTED_OPERATOR_TARGET, overrides
        assert not any(s.options.get("expert") for s in specs), overrides


@pytest.mark.slow
@pytest.mark.timeout(900)  # 102 s alone; 240 s beside the other test worker (make test), more beside other load
def test_one_seeded_cloth_episode_through_the_stack_succeeds(tmp_path, hermetic_home):
    """The expert moves the emulated leader arms, the scripted phone and the scripted headset;
    the recorder labels the episode with the task's success check. (The episode may take 240 s:
    it ends on success, 52-62 s in real time; beside three CPU-bound processes the simulation
    runs at 0.23-0.6 of real time, the expert's walk and its timeouts with it, and it took 82-92 s.)"""
    cameras = [f"robot.cameras.{c}.{k}={v}" for c in ("head", "left_wrist", "right_wrist")
               for k, v in (("width", 160), ("height", 120))]
    proc = subprocess.run([sys.executable, "-m", "modpack.cli.main", "record", *CFG, "modules=[arms,base,head]",
                           "episodes=1", "duration=240", "task.max_episode_s=240", f"record.root={tmp_path}",
                           "dashboard=false", "modules.arms.comm_retries=20", f"bus.listen=[tcp/127.0.0.1:{free_port()}]", "modules.base.host=127.0.0.1", f"modules.base.port={free_port()}", *cameras],
                          capture_output=True, text=True, timeout=850, env={**os.environ, "MODPACK_EXPERT_LOG": "1"})
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    attrs = zarr.open_group(str(tmp_path / "cloth" / "episode_000001"), mode="r").attrs
    assert attrs["sim"]["seed"] == 1
    steps = "\n".join(line[:200] for line in proc.stderr.splitlines() if line.startswith("expert:"))
    assert attrs["outcome"] == "success" and attrs["sim"]["success"] is True, f"{dict(attrs)}\n{steps}"


@pytest.mark.slow
@pytest.mark.timeout(900)  # about 70 s alone
def test_every_recorded_episode_begins_at_rest_at_home_not_with_the_last_ones_swing_back(tmp_path, hermetic_home):
    """The reset puts the follower home while the leader arms are where the last episode left
    them: the second episode must still begin with the robot at rest at home (it began with a
    1.45 rad swing out and back before the expert waited for the episode and the recorder for
    the follower, recording.reset_settle)."""
    cameras = [f"robot.cameras.{c}.{k}={v}" for c in ("head", "left_wrist", "right_wrist")
               for k, v in (("width", 96), ("height", 72))]
    proc = subprocess.run([sys.executable, "-m", "modpack.cli.main", "record", *CFG, "modules=[arms,base,head]",
                           "episodes=2", "duration=25", f"record.root={tmp_path}", "record.stop_on_success=false",
                           "dashboard=false", "modules.arms.comm_retries=20", f"bus.listen=[tcp/127.0.0.1:{free_port()}]",
                           "modules.base.host=127.0.0.1", f"modules.base.port={free_port()}", *cameras],
                          capture_output=True, text=True, timeout=850)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    model = RobotModel(compose(CFG + ["modules=[arms,base,head]"]).robot)
    first = zarr.open_group(str(tmp_path / "cloth" / "episode_000001"), mode="r")
    second = zarr.open_group(str(tmp_path / "cloth" / "episode_000002"), mode="r")
    left_at = max(float(np.max(np.abs(first[f"cmd/{g}/position"][-1] - model.groups[g].home)))
                  for g in ("left_arm", "right_arm"))
    assert left_at > 0.2, f"the first episode must end with an arm away from home ({left_at:.2f} rad) to test anything"
    for g in ("left_arm", "right_arm", "neck"):
        for kind in ("cmd", "state"):
            t, q = second[f"{kind}/{g}/t"][:], second[f"{kind}/{g}/position"][:]
            opening = q[t - t[0] < 2.0]
            assert np.max(np.abs(opening - q[0])) < 0.03, f"{kind}/{g} moves in the episode's first 2 s"
            assert np.max(np.abs(q[0] - model.groups[g].home)) < 0.1, f"{kind}/{g} begins {q[0]}, not home"
    pose = second["state/base/pose"][:]
    t = second["state/base/t"][:]
    assert np.max(np.abs(pose[t - t[0] < 2.0] - pose[0])) < 0.01 and np.max(np.abs(pose[0])) < 0.1, pose[0]
