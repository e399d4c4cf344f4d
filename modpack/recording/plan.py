"""What a recording keeps, and which writer process writes what, from the composed config."""

from __future__ import annotations

from dataclasses import dataclass

from modpack.bus import keys
from modpack.bus.messages import BaseCommand, BaseState, CameraFrame, DepthFrame, JointCommand, JointState, Wrench
from modpack.runtime import registry
from modpack.runtime.plan import enabled_modules
from modpack.runtime.supervisor import ProcessSpec

RECORDER_TARGET = "modpack.recording.recorder:Recorder"
WRITER_TARGET = "modpack.recording.writer:Writer"


@dataclass(frozen=True)
class StreamSpec:
    name: str  # stream name on the bus (e.g. state/left_arm)
    message: str  # "package.module:Class" of its message type
    image: bool = False  # a camera stream (RGB or depth): written by a camera writer


def stream_spec(name: str, cls: type, image: bool = False) -> StreamSpec:
    return StreamSpec(name, f"{cls.__module__}:{cls.__qualname__}", image)


def recorded_streams(cfg) -> list[StreamSpec]:
    """The robot side's streams (commands, states, wrenches, cameras) and every enabled module's
    data streams (Module.outputs), each once."""
    robot = cfg.robot
    streams = []
    for group, g in robot.groups.items():
        streams.append(stream_spec(keys.command_stream(group), JointCommand))
        streams.append(stream_spec(keys.state_stream(group), JointState))
        if g.wrench_sensor:
            streams.append(stream_spec(keys.wrench_stream(group), Wrench))
    if robot.base is not None:
        streams += [stream_spec(keys.BASE_COMMAND, BaseCommand), stream_spec(keys.BASE_STATE, BaseState)]
    for name, cam in robot.cameras.items():
        streams.append(stream_spec(keys.camera_stream(name), CameraFrame, image=True))
        if cam.depth:
            streams.append(stream_spec(keys.depth_stream(name), DepthFrame, image=True))
    for module in enabled_modules(cfg):
        for stream, cls in registry.modules.get(module).outputs(cfg).items():
            streams.append(stream_spec(stream, cls))
    seen, unique = set(), []
    for s in streams:
        if s.name not in seen:
            seen.add(s.name)
            unique.append(s)
    return unique


def writer_assignment(streams: list[StreamSpec], camera_writers: int) -> dict[str, list[StreamSpec]]:
    """`writer-state` takes every non-camera stream; cameras go round-robin to
    `writer-cam<i>`, an RGB-D camera's depth with its RGB."""
    plan: dict[str, list[StreamSpec]] = {"writer-state": [s for s in streams if not s.image]}
    cameras: list[list[StreamSpec]] = []
    for s in streams:
        if s.image:
            rgb = s.name[: -len("/depth")] if s.name.endswith("/depth") else s.name
            for bundle in cameras:
                if bundle[0].name == rgb:
                    bundle.append(s)
                    break
            else:
                cameras.append([s])
    n = max(1, min(int(camera_writers), len(cameras)))
    for i, bundle in enumerate(cameras):
        plan.setdefault(f"writer-cam{i % n}", []).extend(bundle)
    return {name: specs for name, specs in plan.items() if specs}


def recorder_specs(cfg, streams: list[StreamSpec] | None = None, dataset: str | None = None,
                   sim_split: str = "demo", success_hold: float | None = None,
                   sim_seeds: list[int] | None = None, settle: str | None = None) -> list[ProcessSpec]:
    """The writers, then the main recorder (started last: it opens the first episode only once
    every writer is listening). `dataset`: the dataset's name under record.root (default: the
    task's); `sim_split`, `success_hold`: see recording.sim_episodes.SimEpisodes; `sim_seeds`:
    the seeds of the run's episodes in turn (default: each episode's number); `settle`: after a
    reset, the episode waits for the follower to agree with the operator's commands ("agree"),
    and with the commands at rest too ("rest": the expert), or not at all (None, the default:
    where a policy's player ramps in itself, or nothing resets); see recording.reset_settle."""
    streams = recorded_streams(cfg) if streams is None else streams
    assignment = writer_assignment(streams, cfg.record.camera_writers)
    # an episode open at shutdown is closed first: each gets the recorder's patience and more,
    # renewed while it still writes (a loaded host's backlog), up to record.stop_limit
    grace = float(cfg.record.close_timeout) + 5.0
    stopping = {"stop_grace": grace, "stop_limit": float(cfg.record.stop_limit)}  # the supervisor never takes less than the grace
    specs = [ProcessSpec(name, WRITER_TARGET, {"streams": [[s.name, s.message] for s in specs]}, **stopping)
             for name, specs in assignment.items()]
    from modpack.recording.sim_episodes import SimEpisodes

    specs.append(ProcessSpec("recorder", RECORDER_TARGET, {
        "writers": list(assignment), "streams": [s.name for s in streams],
        "sim_resets": SimEpisodes.wanted(cfg), "dataset": dataset, "sim_split": sim_split,
        "success_hold": success_hold, "sim_seeds": list(sim_seeds or []), "settle": settle}, **stopping))
    return specs
