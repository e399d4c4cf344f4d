"""`modpack bench sim`: what the physics simulation costs on this machine.

- physics: bridge ticks per second of the MuJoCo follower (read, write, step) and raw
  `mj_step` rate, for each robot in its task's scene;
- render: milliseconds per frame of each camera (RGB, or RGB-D from one draw);
- cloth: MuJoCo flex cloth grids against the soft proxy the cloth task uses;
- stack: the teleop stack (bridge, renderer, scripted operator) run twice in one bench,
  cameras on and off: the bridge's rate and period-error p99, the renderer's frame rate,
  and the real-time factor (simulated seconds per wall-clock second, from `sim/state`).
"""

from __future__ import annotations

import time

import modpack.sim.physics  # noqa: F401  (OpenGL backend before mujoco)

import mujoco
from modpack.bus import keys
from modpack.bus.messages import SimState
from modpack.config import compose
from modpack.robots.model import RobotModel
from modpack.sim.physics.follower import MujocoFollower, build_task
from modpack.sim.physics.offscreen import OffscreenRenderer
from modpack.sim.physics.scene import SimScene

SCENES = [("arx5", "cloth"), ("rby1m", "box")]  # each robot in the paper's task for it


def _cfg(robot: str, task: str, extra=()):
    return compose([f"robot={robot}", f"task={task}", "robot.bridge.backend=mujoco", *extra])


def physics_rates(seconds: float = 2.0) -> list[dict]:
    rows = []
    for robot, task in SCENES:
        cfg = _cfg(robot, task)
        f = MujocoFollower(cfg.robot, RobotModel(cfg.robot), cfg.task)
        f.start()
        state = f.read(0.0)
        hold = {k: v.position for k, v in state.groups.items()}
        grip = {k: float(v.gripper[0]) for k, v in state.groups.items() if v.gripper.size}
        n, t0, now = 0, time.perf_counter(), 0.0
        while time.perf_counter() - t0 < seconds:
            now += 0.002
            f.read(now)
            f.write(hold, grip, state.base_pose, 0.002)
            n += 1
        ticks = n / (time.perf_counter() - t0)
        m, d = f.m, f.d
        k, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds / 2:
            mujoco.mj_step(m, d)
            k += 1
        rows.append({"scene": f"{robot} {task}", "nq": m.nq, "nbody": m.nbody, "ticks_per_s": ticks,
                     "steps_per_s": k / (time.perf_counter() - t0)})
    return rows


def render_times(frames: int = 30, sizes=((240, 320), None)) -> list[dict]:
    """ms per frame of every camera; `None` in sizes means the configured resolution."""
    rows = []
    for robot, task in SCENES:
        cfg = _cfg(robot, task)
        scene = SimScene(cfg.robot, RobotModel(cfg.robot), build_task(cfg.task))
        scene.task.reset(scene, 0)
        for size in sizes:
            for name, cam in cfg.robot.cameras.items():
                h, w = size or (int(cam.height), int(cam.width))
                r = OffscreenRenderer(scene.m, h, w)
                r.render(scene.d, scene.cameras[name], depth=cam.depth)
                t0 = time.perf_counter()
                for _ in range(frames):
                    r.render(scene.d, scene.cameras[name], depth=cam.depth)
                ms = 1000 * (time.perf_counter() - t0) / frames
                r.close()
                rows.append({"robot": robot, "camera": name, "size": f"{w}x{h}", "depth": bool(cam.depth), "ms": ms})
    return rows


def cloth_models(seconds: float = 1.0) -> list[dict]:
    """Steps per second of a cloth dropped on a counter: flex grids and the task's proxy."""
    rows = []
    for n in (6, 9):
        xml = f"""<mujoco><option timestep="0.002" integrator="implicitfast"/><worldbody>
          <geom type="plane" size="2 2 1"/><geom type="box" size=".3 .3 .35" pos="0 0 .35"/>
          <flexcomp name="cloth" type="grid" count="{n} {n} 1" spacing="{0.3 / (n - 1):.4f} {0.3 / (n - 1):.4f} 0.05"
            pos="0 0 0.75" radius="0.004" dim="2" mass="0.1">
            <contact condim="3" solref="0.003" selfcollide="none"/><edge equality="true" damping="0.001"/>
          </flexcomp></worldbody></mujoco>"""
        m = mujoco.MjModel.from_xml_string(xml)
        rows.append({"model": f"flex {n}x{n} grid alone", "steps_per_s": _step_rate(m, seconds)})
    cfg = _cfg("arx5", "cloth")
    scene = SimScene(cfg.robot, RobotModel(cfg.robot), build_task(cfg.task))
    scene.task.reset(scene, 0)
    rows.append({"model": "soft proxy, with the arx5 robot", "steps_per_s": _step_rate(scene.m, seconds, scene.d)})
    return rows


def _step_rate(m, seconds: float, d=None) -> float:
    d = d or mujoco.MjData(m)
    k, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        mujoco.mj_step(m, d)
        k += 1
    return k / (time.perf_counter() - t0)


def stack_run(robot: str, task: str, seconds: float, cameras: bool, camera_size=(240, 320)) -> dict:
    """The teleop stack (bridge + renderer + scripted operator) for `seconds`; its figures."""
    from modpack.runtime.plan import plan_teleop
    from modpack.runtime.supervisor import Supervisor

    h, w = camera_size
    base = compose([f"robot={robot}"])
    extra = ["operator=scripted", "dashboard=false", "bus.listen=[tcp/127.0.0.1:0]"]
    for name in base.robot.cameras:
        extra += [f"robot.cameras.{name}.width={w}", f"robot.cameras.{name}.height={h}"]
    cfg = _cfg(robot, task, extra)
    if not cameras:
        cfg.robot.cameras = {}
    samples: list[tuple[float, float]] = []
    subscribed = []

    def on_tick(sup) -> None:
        if not subscribed and sup.bus is not None:
            subscribed.append(sup.bus.subscribe(keys.SIM_STATE, SimState,
                                                lambda msg: samples.append((msg.stamp, msg.sim_time))))

    report = Supervisor(cfg, plan_teleop(cfg), on_tick=on_tick).run(seconds)
    if not report.ok:
        raise RuntimeError("; ".join(f"{f.process}: {f.reason}" for f in report.failures))
    out = {"cameras": cameras, "elapsed": report.elapsed}
    for name, st in report.stats.items():
        out[name] = {"rate_hz": st.rate_hz, "target_hz": st.target_hz, "p50": st.period_err_p50_ms,
                     "p99": st.period_err_p99_ms}
    if len(samples) > 2:
        (w0, s0), (w1, s1) = samples[len(samples) // 10], samples[-1]  # past start-up
        out["real_time_factor"] = (s1 - s0) / (w1 - w0)
    return out


def ratio(on: float, off: float) -> float:
    return float(on / off) if off else float("nan")
