"""The expert operator (operator=scripted with a task that names an expert plan): a simulated
person who solves the task by moving the operator's devices, never the robot.

It reads privileged task state (the object poses in `sim/state`'s task report) and the
robot's measured state, runs the task's plan (`modpack.operators.expert_plan`), and sends
device targets on the bus: `operator/hand/<arm>` (the follower joints the operator's hand
holds the leader at, and the gripper opening its trigger asks for), `operator/walk` (where the
operator walks the base to) and `operator/head` (the head camera pose the operator looks
with). The device emulators follow them: the leader-arm emulator's hand, the scripted phone
(WebXR websocket) and the scripted headset (gRPC). So every command still comes from the
arms, base and head modules, through the bus and the bridge, as a person's would.

Each new seed in `sim/state` (the recorder's reset between episodes) restarts the plan: the
devices go back to the robot's home pose, where the reset put the follower. Under `modpack
record` (option `episodes`) the task then waits for the episode to open (`record/episode`),
as a person presses start once the leaders are back, so an episode begins at rest.
"""

from __future__ import annotations

import json
import os
import sys

import numpy as np

from modpack.bus import keys
from modpack.bus.messages import BaseCommand, BaseState, JointCommand, JointState, PoseTarget, SimState
from modpack.operators.expert_plan import Observation
from modpack.operators.world_clock import WorldClock
from modpack.robots.model import RobotModel
from modpack.recording.messages import EPISODE_STREAM, EpisodeEvent
from modpack.runtime.process import LoopProcess, import_target


HEAD_COMMAND_FRESH = 0.5  # s: an older neck command is not where the head module holds the neck now


def quaternion_wxyz(R: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return np.array([w, x, y, z])


class ExpertOperator(LoopProcess):
    kind = "operator"

    def __init__(self, cfg, bus, name, options=None):
        super().__init__(cfg, bus, name, options)
        self.rate_hz = float(cfg.operator.scripted.expert_rate_hz)
        self.model = RobotModel(cfg.robot)
        self.plan = import_target(self.options["plan"])(cfg, self.model)
        self.seed: int | None = None
        self.objects: dict[str, np.ndarray] = {}
        self.report_seed: int | None = None
        self.world_since = 0.0  # bridge stamp of the first report of the current world
        self.episodes = 0
        self.last_success = None
        self._phase = ""
        self.await_episodes = bool(self.options.get("episodes"))  # the plan starts when an episode opens
        self.episode_open = False
        self.sim_clock = (0.0, 0.0)  # (simulated time, monotonic stamp) of the last sim/state
        self.world_clock = WorldClock()  # the simulation's pace, which the walk is closed on
        self._clock_mark = None

    def setup(self) -> None:
        bus = self.bus
        groups = self.plan.arms + [self.plan.head_group]
        self.state_subs = {g: bus.subscribe(keys.state_stream(g), JointState) for g in groups}
        self.base_sub = bus.subscribe(keys.BASE_STATE, BaseState)
        # the neck's command, which the plan brings home after a reset (ExpertPlan._recentre)
        self.head_cmd_sub = bus.subscribe(keys.command_stream(self.plan.head_group), JointCommand)
        bus.subscribe(keys.SIM_STATE, SimState, self._on_sim)
        self.hand_pubs = {g: bus.publisher(keys.operator_hand_stream(g), JointCommand) for g in self.plan.arms}
        self.walk_pub = bus.publisher(keys.OPERATOR_WALK, BaseCommand)
        self.head_pub = bus.publisher(keys.OPERATOR_HEAD, PoseTarget)
        if self.await_episodes:
            bus.subscribe(EPISODE_STREAM, EpisodeEvent, self._on_episode)

    def _on_episode(self, msg: EpisodeEvent) -> None:
        self.episode_open = msg.action == "open"

    def _on_sim(self, msg: SimState) -> None:
        self.world_clock.observe(float(msg.sim_time), float(msg.stamp))
        if not msg.task:
            return
        try:
            report = json.loads(msg.task)
        except ValueError:
            return
        self.objects = {k: np.asarray(v, float) for k, v in report.get("objects", {}).items()}
        if int(msg.seed) != self.report_seed:
            self.world_since = float(msg.stamp)  # states sent before this may be the last world's
        self.report_seed = int(msg.seed)
        self.sim_clock = (float(msg.sim_time), float(msg.stamp))
        self.last_success = report.get("success")

    def _observe(self, now: float) -> Observation | None:
        # read once: _on_sim runs on the bus's thread (it writes world_since before report_seed)
        seed, since, objects = self.report_seed, self.world_since, self.objects
        if seed is None or self.base_sub.latest is None:
            return None
        if any(s.latest is None for s in self.state_subs.values()):
            return None
        if seed != self.seed and (self.base_sub.latest.stamp <= since or any(
                s.latest.stamp <= since for s in self.state_subs.values())):
            return None  # a new world: plan it from states read after its reset, not the last world's
        joints = {g: np.asarray(s.latest.position, float) for g, s in self.state_subs.items()}
        grippers = {g: float(s.latest.gripper[0]) if len(s.latest.gripper) else 0.0 for g, s in self.state_subs.items()}
        base = self.base_sub.latest
        pose, v = np.asarray(base.pose, float).copy(), np.asarray(base.velocity, float)
        c, s = np.cos(pose[2]), np.sin(pose[2])
        velocity = np.array([c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]])  # base frame -> odometry frame
        head_cmd, age = self.head_cmd_sub.latest, self.head_cmd_sub.stats.age(now)
        head_command = (np.asarray(head_cmd.position, float).copy()
                        if head_cmd is not None and age is not None and age <= HEAD_COMMAND_FRESH else None)
        return Observation(now=now, seed=seed, objects=dict(objects), joints=joints,
                           grippers=grippers, base=pose, base_velocity=velocity, world=self.world_clock.advance(now),
                           head_command=head_command)

    def step(self, now: float) -> None:
        obs = self._observe(now)
        if obs is None:
            return
        if obs.seed != self.seed:  # a new episode's world (or the first): plan it afresh
            self.seed = obs.seed
            self.episodes += 1
            self.episode_open = False  # the last episode's (its close may have been lost): wait for this one's open
            self.plan.start(obs, hold=self.await_episodes)
        if self.plan.holding and self.episode_open:
            self.plan.release(obs)
        targets = self.plan.step(obs)
        if self.plan.phase != self._phase:
            self._phase = self.plan.phase
            if os.environ.get("MODPACK_EXPERT_LOG"):  # a line per step, for tuning a plan
                where = {k: np.round(v[:3], 3).tolist() for k, v in obs.objects.items()}
                (sim, wall), (sim0, wall0) = self.sim_clock, self._clock_mark or self.sim_clock
                self._clock_mark = self.sim_clock
                rtf = f"real-time factor {(sim - sim0) / (wall - wall0):.2f}, " if wall > wall0 and sim >= sim0 else ""
                print(f"expert: seed {self.seed} +{now - self.plan.episode_started:.1f} s: {self._phase}; "
                      f"{rtf}base {np.round(obs.base, 3).tolist()}, {where}, success {self.last_success}, "
                      f"hands {self._hand_errors(obs, targets)}, neck {self._neck(obs)}",
                      file=sys.stderr, flush=True)
        for g, (q, opening) in targets.hands.items():
            self.hand_pubs[g].put(JointCommand(position=np.asarray(q, float), gripper=np.array([opening])))
        if targets.walk is not None:
            x, y, yaw = (float(v) for v in targets.walk)
            self.walk_pub.put(BaseCommand(x=x, y=y, yaw=yaw))
        if targets.head is not None:
            self.head_pub.put(PoseTarget(position=np.asarray(targets.head.translation, float),
                                         quaternion=quaternion_wxyz(targets.head.rotation)))

    def _neck(self, obs: Observation) -> str:
        """The neck's measured joints and its command, and the command's distance from home."""
        q = np.round(obs.joints[self.plan.head_group], 2).tolist()
        if obs.head_command is None:
            return f"{q} (no fresh command)"
        home = self.plan.neck_home
        off = float(np.max(np.abs(obs.head_command - home))) if obs.head_command.shape == home.shape else float("nan")
        return f"{q}, commanded {np.round(obs.head_command, 2).tolist()} ({off:.2f} rad from home)"

    @staticmethod
    def _hand_errors(obs: Observation, targets) -> str:
        """Each arm's largest joint error (follower vs the hand's target) and its gripper."""
        return ", ".join(f"{g} {np.max(np.abs(obs.joints[g] - q)):.3f} rad, grip {obs.grippers[g]:.3f}/{w:.3f} m"
                         for g, (q, w) in targets.hands.items())

    def status(self) -> str:
        if self.seed is None:
            return "waiting for the task's state"
        return f"episode seed {self.seed}: {self.plan.phase}, success {self.last_success}"
