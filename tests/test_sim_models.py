"""The MuJoCo models, as mujoco_menagerie tests its models: every robot, alone and in every
task scene, compiles, steps 1 s under random controls within their ranges with no MuJoCo
warning and no non-finite value, and is deterministic for a seed. The tasks' resets, splits
and success checks, and the wrist sensors' wrench, are checked against the physics."""

from __future__ import annotations

import itertools

import modpack.sim.physics  # noqa: F401  (OpenGL backend before mujoco)

import mujoco
import numpy as np
import pytest

from modpack.config import compose
from modpack.robots.model import RobotModel
from modpack.runtime import registry
from modpack.sim.physics.follower import MujocoFollower, build_task
from modpack.sim.physics.scene import SimScene
from modpack.tasks.base import scenario_for_seed

ROBOTS = ["arx5", "rby1m"]
SCENES = [(r, t) for r in ROBOTS for t in [None, "cloth", "box"]]


def make_scene(robot: str, task: str | None) -> SimScene:
    cfg = compose([f"robot={robot}"] + ([f"task={task}"] if task else ["~task"]))
    return SimScene(cfg.robot, RobotModel(cfg.robot), build_task(cfg.task))


def random_rollout(scene: SimScene, seed: int, seconds: float = 1.0) -> np.ndarray:
    m, d = scene.m, scene.d
    if scene.task is not None:
        scene.task.reset(scene, seed)
    else:
        scene.home()
    rng = np.random.default_rng(seed)
    lo = np.where(m.actuator_ctrllimited, m.actuator_ctrlrange[:, 0], -1.0)
    hi = np.where(m.actuator_ctrllimited, m.actuator_ctrlrange[:, 1], 1.0)
    steps = int(seconds / m.opt.timestep)
    for k in range(steps):
        if k % 50 == 0:  # a new random target 10 times a second
            d.ctrl[:] = rng.uniform(lo, hi)
        mujoco.mj_step(m, d)
        assert np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel)), f"non-finite state at step {k}"
    warnings = {mujoco.mjtWarning(i).name: w.number for i, w in enumerate(d.warning) if w.number}
    assert not warnings, f"MuJoCo warned: {warnings}"
    return d.qpos.copy()


@pytest.mark.slow
@pytest.mark.parametrize("robot,task", SCENES, ids=[f"{r}-{t or 'empty'}" for r, t in SCENES])
def test_model_steps_under_random_controls_and_is_deterministic(robot, task):
    scene = make_scene(robot, task)
    first = random_rollout(scene, seed=3)
    second = random_rollout(scene, seed=3)
    np.testing.assert_array_equal(first, second)
    assert not np.array_equal(first, random_rollout(scene, seed=4)), "a different seed must move differently"


def test_tasks_are_registered_with_their_paper_splits():
    assert {"cloth", "box"} <= set(registry.tasks.names())
    cloth, box = registry.tasks.get("cloth"), registry.tasks.get("box")
    assert sum(cloth.demo_split.values()) == 125 and sum(cloth.rollout_split.values()) == 25
    assert sum(box.demo_split.values()) == 102 and sum(box.rollout_split.values()) == 20


@pytest.mark.parametrize("task", ["cloth", "box"])
def test_consecutive_seeds_reproduce_the_split_table(task):
    cls = registry.tasks.get(task)
    for split in (cls.demo_split, cls.rollout_split):
        n = sum(split.values())
        for start in (0, 17):
            counts = {}
            for seed in range(start, start + n):
                s = scenario_for_seed(split, seed)
                counts[s] = counts.get(s, 0) + 1
            assert counts == split


@pytest.mark.parametrize("robot,task", [("arx5", "cloth"), ("rby1m", "box")])
def test_reset_is_deterministic_and_starts_unsolved(robot, task):
    scene = make_scene(robot, task)
    a = scene.task.reset(scene, 11)
    qa = scene.d.qpos.copy()
    b = scene.task.reset(scene, 11)
    np.testing.assert_array_equal(qa, scene.d.qpos)
    assert a == b
    scene.task.reset(scene, 12)
    assert not np.array_equal(qa, scene.d.qpos), "another seed places the objects elsewhere"
    for _ in range(250):
        mujoco.mj_step(scene.m, scene.d)
    assert not scene.task.success(scene)


@pytest.mark.parametrize("robot,task", [("arx5", "cloth"), ("rby1m", "box")])
def test_a_rollout_never_repeats_the_placement_of_the_demonstration_with_its_number(robot, task):
    scene = make_scene(robot, task)
    t = scene.task
    # a seed whose scenario is the same in both tables: only the placement can tell them apart
    seed = next(s for s in range(1, 200) if scenario_for_seed(t.demo_split, s) == scenario_for_seed(t.rollout_split, s))
    assert t.reset(scene, seed, "demo") == t.reset(scene, seed, "rollout")
    rollout = scene.d.qpos.copy()
    t.reset(scene, seed, "rollout")
    np.testing.assert_array_equal(rollout, scene.d.qpos)  # deterministic
    t.reset(scene, seed, "demo")
    assert not np.array_equal(rollout, scene.d.qpos), "the rollout was placed as the demonstration was"


def settle(scene: SimScene, seconds: float = 1.5) -> None:
    for _ in range(int(seconds / scene.m.opt.timestep)):
        mujoco.mj_step(scene.m, scene.d)


def test_cloth_succeeds_only_inside_the_basket():
    scene = make_scene("arx5", "cloth")
    task = scene.task
    for seed, (dx, expect) in itertools.product((0, 1), ((0.0, True), (0.6, False))):
        which = task.reset(scene, seed)
        basket = scene.d.mocap_pos[task.basket_mocap].copy()
        side = 1 if which["basket"] == "left" else -1
        assert np.sign(basket[1]) == side
        adr = task.cloth_qpos
        scene.d.qpos[adr:adr + 3] = basket + [dx, 0, 0.3]  # dropped from 30 cm, into it or beside it
        settle(scene)
        assert task.success(scene) is expect, (seed, dx)


def test_box_succeeds_only_on_the_free_shelf():
    scene = make_scene("rby1m", "box")
    task, p = scene.task, scene.task.params
    for seed in (0, 1):
        which = task.reset(scene, seed)
        rack_x, rack_y = p.rack_pos
        # The box on the free shelf, slid in from the side opposite the other box's place.
        target = task._shelf_top(which["shelf"])
        scene.d.qpos[task.box_qpos:task.box_qpos + 7] = [rack_x, rack_y + 0.02, target + p.box_half[2] + 0.01, 1, 0, 0, 0]
        settle(scene)
        assert task.success(scene), which
        # On the floor next to the rack: not a success.
        scene.d.qpos[task.box_qpos:task.box_qpos + 7] = [rack_x + 0.6, rack_y, p.box_half[2] + 0.01, 1, 0, 0, 0]
        scene.d.qvel[:] = 0
        settle(scene)
        assert not task.success(scene)


def test_wrist_wrench_reads_an_external_push_in_the_root_frame():
    """A 10 N push up on the gripper reads +10 N along world z, rotated into the group's root
    frame, with the gripper's own weight tared out; no push reads about zero."""
    cfg = compose(["robot=rby1m", "robot.bridge.backend=mujoco", "~task"])
    f = MujocoFollower(cfg.robot, RobotModel(cfg.robot), None)
    f.start()
    hold = {k: v.position for k, v in f.read(0).groups.items()}
    for _ in range(100):
        f.write(hold, {}, None, 0.002)
    rest = f.read(0).wrenches["left_arm"]
    assert np.linalg.norm(rest[:3]) < 0.2, rest
    g = f.scene.groups["left_arm"]
    f.d.xfrc_applied[g.gripper_body] = [0, 0, 10.0, 0, 0, 0]
    for _ in range(200):
        f.write(hold, {}, None, 0.002)
    push = f.read(0).wrenches["left_arm"]
    root = f.d.xmat[g.root_body].reshape(3, 3)
    np.testing.assert_allclose(root @ push[:3], [0, 0, 10.0], atol=0.3)


def test_a_typo_in_a_task_sim_block_is_one_config_line():
    from modpack.config.compose import ConfigError

    with pytest.raises(ConfigError, match="shelf_hieghts"):
        compose(["task=box", "+task.sim.shelf_hieghts=3"])
    with pytest.raises(ConfigError, match="cloth_mass"):
        compose(["task=cloth", "+task.sim.cloth_mass=abc"])
    assert compose(["task=box", "+task.sim.box_mass=2.0"]).task.sim.box_mass == 2.0


def test_a_closed_gripper_holds_the_cloth_by_friction_while_the_arm_moves():
    """The cloth's fold between the open fingers, the fingers close, the arm swings: the cloth
    goes with the gripper (friction holds it); with the fingers left open it falls."""
    for close, expect_held in ((True, True), (False, False)):
        scene = make_scene("arx5", "cloth")
        task, m, d = scene.task, scene.m, scene.d
        task.reset(scene, 0)
        g = scene.groups["right_arm"]
        d.ctrl[g.finger_actuators] = 0.044  # wide open
        d.qpos[g.fingers_qpos] = 0.044
        mujoco.mj_forward(m, d)
        site = m.site("right_arm/ee").id
        grip_rot = d.xmat[g.gripper_body].reshape(3, 3)
        closing = grip_rot @ np.asarray(m.jnt_axis[m.joint("right_arm/finger_a").id])
        centre = d.site_xpos[site] - grip_rot @ (scene.layout.tool_axes["right_arm"] * 0.025)
        # the fold's x axis (0.07 m) along the closing direction, its centre between the fingers
        x = closing / np.linalg.norm(closing)
        z = np.cross(x, [0, 1.0, 0]) if abs(x[1]) < 0.9 else np.cross(x, [1.0, 0, 0])
        z /= np.linalg.norm(z)
        R = np.column_stack([x, np.cross(z, x), z])
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, R.reshape(9))
        d.qpos[task.cloth_qpos:task.cloth_qpos + 7] = [*centre, *quat]
        d.qvel[:] = 0
        cloth_bodies = [b for b in range(m.nbody) if m.body(b).name.startswith("cloth")]
        m.body_gravcomp[cloth_bodies] = 1.0  # float while the fingers close
        if close:
            d.ctrl[g.finger_actuators] = 0.0
        for _ in range(250):
            mujoco.mj_step(m, d)
        m.body_gravcomp[cloth_bodies] = 0.0

        def in_gripper_frame() -> np.ndarray:
            rot = d.xmat[g.gripper_body].reshape(3, 3)
            return rot.T @ (d.xpos[task.cloth_body] - d.xpos[g.gripper_body])

        before = in_gripper_frame()
        start = d.ctrl[g.actuators].copy()
        for k in range(750):  # swing the shoulder 0.4 rad in 1.5 s: the gripper moves about 20 cm
            d.ctrl[g.actuators[1]] = start[1] + 0.4 * min(1.0, k / 500)
            mujoco.mj_step(m, d)
        drift = np.linalg.norm(in_gripper_frame() - before)
        held = bool(drift < 0.02 and d.xpos[task.cloth_body][2] > 0.9)
        assert held is expect_held, (close, drift, d.xpos[task.cloth_body])
