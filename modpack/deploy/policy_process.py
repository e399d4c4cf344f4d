"""The policy process: observations from the bus, a chunk of actions out, when the player asks.

The only process of a deploy run that imports torch. It buffers every stream the policy
observes (`buffers.StreamBuffer`), and when the player's request (`deploy/player`) is due, that
is its `need_by` less the inference time it has measured and `deploy.latency_margin`, it
builds the observation with the training code (`datasets.samples.live_anchors` and
`observe`, `policy.images.preprocess`), samples a chunk (DDIM, seeded by deploy.seed, the
episode and the chunk), checks that every action is finite, turns it into commands
(`commands.ActionDecoder`) and publishes it. A stale observed stream or a non-finite action
is sent as the chunk's `stop` instead: the player halts and the robot holds.

With `policy.base_anchor=command` it also buffers the player's own base targets (cmd/base):
the base action is relative to the target commanded at the observation, as training took it
from the recorded cmd/base. That buffer is this run's output, not an observation: it is empty
until the player first commands the base (the measured pose stands in), and never stale.

It runs as background work (SCHED_BATCH): the bridge and the player preempt it.
"""

from __future__ import annotations

import time
import zlib
from typing import Optional

import numpy as np

from modpack.bus import keys
from modpack.bus.messages import BaseCommand, BaseState, CameraFrame, DepthFrame, JointState
from modpack.datasets.samples import live_anchors, observation_spec, observe, observes_base
from modpack.deploy.buffers import StreamBuffer, stale_reason
from modpack.deploy.commands import ActionDecoder, DeployError
from modpack.deploy.messages import CHUNK_STREAM, PLAYER_STREAM, ActionChunk, PlayerState
from modpack.runtime.process import FatalError, LoopProcess

WORKING = ("starting", "ramping", "playing", "holding")  # player phases that want chunks
KEEP_MARGIN = 1.0  # s of each stream kept beyond what the observation reaches back


def execute_count(cfg) -> int:
    """Actions executed from each chunk: deploy.execute, else task.execute, else
    policy.n_action_steps; never more than the chunk holds."""
    chosen = cfg.deploy.execute
    if chosen is None and cfg.task is not None:
        chosen = cfg.task.get("execute")
    if chosen is None:
        chosen = cfg.policy.n_action_steps
    return max(1, min(int(chosen), int(cfg.policy.horizon)))


class PolicyProcess(LoopProcess):
    kind = "policy"
    allows_torch = True
    background = True

    def __init__(self, cfg, bus, name, options=None):
        super().__init__(cfg, bus, name, options)
        self.rate_hz = 100.0  # how often a due request is looked for
        self.checkpoint_path = str(self.options.get("checkpoint") or cfg.deploy.checkpoint)
        self.max_age = float(cfg.deploy.max_observation_age)
        self.margin = float(cfg.deploy.latency_margin)
        self.execute = execute_count(cfg)
        self.player: Optional[PlayerState] = None
        self.episode = ""
        self.episode_seen = 0.0  # s, when this process first heard of the episode
        self.answered = (None, -1)  # (episode, request) last answered
        self.latencies: list[float] = []  # s, observation built to chunk sent
        self.chunks = 0
        self.stopped = ""

    # ------------------------------------------------------------------ setup
    def setup(self) -> None:
        import torch

        from modpack.datasets.reader import DatasetError
        from modpack.policy.errors import PolicyError
        from modpack.robots.model import RobotModel

        torch.set_num_threads(int(self.cfg.deploy.torch_threads))
        self.spec = observation_spec(self.cfg)
        try:
            self.decoder = ActionDecoder(self.cfg, RobotModel(self.cfg.robot))
            self.load()
        except (PolicyError, DeployError, DatasetError) as err:
            raise FatalError(f"{self.kind}: {err}") from None
        self.dt = 1.0 / self.spec.rate_hz
        reach = (self.spec.n_obs_steps - 1) * self.dt
        if self.spec.torque:
            reach += self.spec.torque_history / self.spec.torque_rate_hz
        keep = reach + KEEP_MARGIN
        self.buffers: dict[str, StreamBuffer] = {}
        bus = self.bus
        for image in self.spec.images:
            if image.stream not in self.buffers:
                cls, column = (CameraFrame, "image") if image.kind == "rgb" else (DepthFrame, "depth")
                self._buffer(image.stream, cls, (column,), keep)
        anchor_stream = keys.camera_stream(self.spec.anchor)
        if anchor_stream not in self.buffers:
            self._buffer(anchor_stream, CameraFrame, ("image",), keep)
        self.anchor_stream = anchor_stream
        state_columns: dict[str, set] = {}
        for stream, column in self.spec.proprio:
            state_columns.setdefault(stream, set()).add(column)
        for stream in self.spec.torque:
            state_columns.setdefault(stream, set()).add("effort")
        for group in self.decoder.layout.groups:  # the neck solver's other joints, and its warm start
            state_columns.setdefault(keys.state_stream(group), set()).add("position")
        for stream, columns in state_columns.items():
            self._buffer(stream, JointState, tuple(sorted(columns)), keep)
        if observes_base(self.spec):
            self._buffer(keys.BASE_STATE, BaseState, ("pose",), keep)
        self.commanded: dict[str, StreamBuffer] = {}  # what the player sent (not observed: never waited for, never stale)
        if observes_base(self.spec) and self.spec.base_anchor == "command":
            buf = self.commanded[keys.BASE_COMMAND] = StreamBuffer(("x", "y", "yaw"), keep)
            bus.subscribe(keys.BASE_COMMAND, BaseCommand, buf.add)
        bus.subscribe(PLAYER_STREAM, PlayerState, self._on_player)
        self.chunk_pub = bus.publisher(CHUNK_STREAM, ActionChunk)

    def load(self) -> None:
        """The policy: the checkpoint's model on the run's device (PolicyError, DeployError for
        one that cannot run here). A process that is not a network overrides this."""
        from modpack.policy import checkpoint
        from modpack.policy.distributed import resolve_device

        ckpt = checkpoint.load(self.checkpoint_path)
        checkpoint.check_matches(ckpt, str(self.cfg.robot.name), self.spec.layout())
        self.device = resolve_device(str(self.cfg.device))
        self.policy = self.build(ckpt).to(self.device)
        self.image_size = int(self.policy.shape.image_size)
        self.depth_max = float(self.cfg.policy.depth_max)

    def build(self, ckpt):
        """The policy a checkpoint holds (a test double overrides this), sampled in this run's
        policy.num_inference_steps DDIM steps (deploy may choose fewer than training's)."""
        from modpack.policy import checkpoint
        from modpack.policy.model.policy import schedulers

        policy = checkpoint.build_policy(ckpt)
        policy.ddpm, policy.ddim = schedulers(self.cfg.policy)
        return policy

    def _buffer(self, stream: str, cls: type, columns: tuple[str, ...], keep: float) -> None:
        buf = self.buffers[stream] = StreamBuffer(columns, keep)
        self.bus.subscribe(stream, cls, buf.add)

    def _on_player(self, msg: PlayerState) -> None:
        self.player = msg

    # ------------------------------------------------------------------ loop
    def step(self, now: float) -> None:
        p = self.player
        if p is None:
            return
        if p.episode != self.episode:  # a new episode: nothing observed before it counts
            self.episode, self.episode_seen = p.episode, now
            for buf in (*self.buffers.values(), *self.commanded.values()):
                buf.clear()
        if p.phase not in WORKING or p.request < 0 or self.answered == (p.episode, p.request):
            return
        if now < p.need_by - self.expected_latency() - self.margin:
            return
        if any(len(buf) == 0 for buf in self.buffers.values()) and now - self.episode_seen < self.max_age:
            return  # the episode just opened: every stream's first sample since then is on its way
        self.answered = (p.episode, p.request)
        self.chunk_pub.put(self.chunk_for(p, now))

    def expected_latency(self) -> float:
        if not self.latencies:
            return 0.5
        return float(np.percentile(self.latencies[-20:], 90))

    def chunk_for(self, p: PlayerState, now: float) -> ActionChunk:
        started = time.monotonic()
        stale = self._stale(started)
        if stale:
            return self._stop(p, stale)
        obs, t_obs, base_pose, measured = self.observation()
        actions = self.infer(obs, p)
        if not np.all(np.isfinite(actions)):
            return self._stop(p, "non-finite action from the policy")
        commands = self.decoder.commands(actions, base_pose, measured)
        latency = time.monotonic() - started
        self.latencies.append(latency)
        self.chunks += 1
        return ActionChunk(episode=p.episode, request=p.request, t_obs=t_obs, dt=self.dt, execute=self.execute,
                           commands=commands, inference_ms=latency * 1e3, stop="")

    def _stop(self, p: PlayerState, reason: str) -> ActionChunk:
        self.stopped = reason
        return ActionChunk(episode=p.episode, request=p.request, t_obs=0.0, dt=self.dt, execute=0,
                           commands=np.zeros((0, self.decoder.layout.dim)), inference_ms=0.0, stop=reason)

    def _stale(self, now: float) -> str:
        return stale_reason({s: buf.newest_arrival() for s, buf in self.buffers.items()}, now, self.max_age)

    # ------------------------------------------------------------------ observation and inference
    def observed(self):
        """(each buffer's snapshot, the anchors, what the spec observes at them, each group's
        newest measured positions): what every observation is built from."""
        snaps = {stream: buf.snapshot() for stream, buf in (*self.buffers.items(), *self.commanded.items())}
        clocks = {stream: snap.clock() for stream, snap in snaps.items()}
        anchors = live_anchors(clocks[self.anchor_stream], self.spec.rate_hz, self.spec.n_obs_steps)
        seen = observe(self.spec, clocks, lambda stream, column: snaps[stream].column(column), anchors)
        measured = {g: snaps[keys.state_stream(g)].column("position")[-1] for g in self.decoder.layout.groups}
        return snaps, anchors, seen, measured

    def observation(self):
        """(the policy's input tensors, the anchor time, the base pose seen, measured positions)."""
        import torch

        from modpack.policy import images

        snaps, anchors, seen, measured = self.observed()
        steps = []
        for row in range(len(anchors)):
            frames = [images.preprocess(snaps[i.stream].item(seen.frames[i.name][row], i.column), i.kind,
                                        self.image_size, self.depth_max) for i in self.spec.images]
            steps.append(torch.stack(frames))
        obs = {"images": torch.stack(steps)[None].to(self.device),
               "proprio": torch.from_numpy(seen.proprio)[None].to(self.device),
               "torque": torch.from_numpy(seen.torque)[None].to(self.device)}
        return obs, float(anchors[-1]), seen.base_pose[-1], measured

    def infer(self, obs: dict, p: PlayerState) -> np.ndarray:
        """One chunk (horizon x action_dim, robot units), seeded by (deploy.seed, episode, chunk)."""
        import torch

        seed = zlib.crc32(f"{int(self.cfg.deploy.seed)}/{p.episode}/{p.request}".encode())
        generator = torch.Generator(device=self.device).manual_seed(seed)
        with torch.inference_mode():
            chunk = self.policy.sample(obs, generator=generator)
        return chunk[0].float().cpu().numpy().astype(np.float64)

    def status(self) -> str:
        if not self.latencies:
            text = "waiting for the first request"
        else:
            recent = np.asarray(self.latencies[-50:]) * 1e3
            text = f"chunks {self.chunks}; inference {np.median(recent):.0f} ms (p99 {np.percentile(recent, 99):.0f})"
        return text + (f"; stopped: {self.stopped}" if self.stopped else "")
