"""A deploy run's config (from the checkpoint) and its processes.

The config is the one `modpack deploy` composes for the checkpoint's robot and task with the
user's overrides, with what the policy was trained on taken from the checkpoint: the robot's
action layout, the task's cameras, torque input and observation rate, and the whole policy
section. An override that contradicts one of them is refused in one line; anything else
(the backend, gains, the bus, deploy.*, record.*) is the user's.
"""

from __future__ import annotations

import re
from typing import Sequence

from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException

from modpack.deploy.commands import DeployError
from modpack.deploy.messages import CHUNK_STREAM, PLAYER_STREAM, ActionChunk, PlayerState
from modpack.recording.plan import recorded_streams, recorder_specs, stream_spec
from modpack.runtime import registry
from modpack.runtime.plan import bridge_spec
from modpack.runtime.supervisor import ProcessSpec

PLAYER_TARGET = "modpack.deploy.player:ChunkPlayer"
REPLAY_TARGET = "modpack.deploy.replay:ReplayProcess"

#: what the policy was trained on: taken from the checkpoint, never from the user's overrides
TRAINED = ("robot.name", "robot.action", "task.name", "task.cameras", "task.use_torque", "task.obs_rate_hz", "policy")
#: inside those, what deploy may choose: fewer DDIM steps trade quality for a faster chunk
AT_DEPLOY = ("policy.num_inference_steps",)


def _named(overrides: Sequence[str], key: str) -> bool:
    return any(re.match(rf"^[+~]{{0,2}}{re.escape(key)}([.=@]|$)", o) for o in overrides)


def _select(cfg, key: str):
    value = OmegaConf.select(cfg, key)
    return OmegaConf.to_container(value, resolve=True) if OmegaConf.is_config(value) else value


def overrides_for(trained_cfg, user: Sequence[str]) -> list[str]:
    """The overrides deploy composes with: the checkpoint's robot and task, then the user's."""
    return [f"robot={trained_cfg.robot.name}", f"task={trained_cfg.task.name}", *user]


def with_policy_defaults(trained_cfg):
    """The trained config with every policy field a checkpoint from before that field existed
    lacks at its default (what such a checkpoint was trained with: a new field's default keeps
    the behaviour from before it), so it is not taken for a contradiction."""
    from modpack.config.schema import PolicyConfig

    if trained_cfg.get("policy") is None:
        return trained_cfg
    defaults = OmegaConf.create(OmegaConf.to_container(OmegaConf.structured(PolicyConfig)))
    out = trained_cfg.copy()
    out.policy = OmegaConf.merge(defaults, trained_cfg.policy)
    return out


def adopt_trained(cfg, trained_cfg, user: Sequence[str]) -> None:
    """Put what the policy was trained on into `cfg`; DeployError for an override against it."""
    trained_cfg = with_policy_defaults(trained_cfg)
    chosen = {key: _select(cfg, key) for key in AT_DEPLOY if _named(user, key)}
    # what may be chosen at deploy names no trained section (policy.num_inference_steps is no
    # override of the rest of `policy`)
    user = [o for o in user if not any(_named([o], key) for key in AT_DEPLOY)]
    for key, value in chosen.items():  # compared as trained, then set back
        OmegaConf.update(cfg, key, OmegaConf.select(trained_cfg, key), merge=True)
    for key in TRAINED:
        mine, theirs = _select(cfg, key), _select(trained_cfg, key)
        if mine == theirs:
            continue
        named = _named(user, key) or (key.startswith("robot.") and _named(user, "robot")) \
            or (key.startswith("task.") and _named(user, "task"))
        if named:
            key, mine, theirs = _first_difference(key, mine, theirs)
            raise DeployError(f"the checkpoint was trained with {key}={_short(theirs)}; this run sets {_short(mine)}: "
                              f"drop that override (deploy takes the robot, cameras, task and policy from the checkpoint)")
        OmegaConf.update(cfg, key, OmegaConf.select(trained_cfg, key), merge=True)
    for key, value in chosen.items():
        OmegaConf.update(cfg, key, value, merge=True)
    _same_observation(cfg, trained_cfg)


def _same_observation(cfg, trained_cfg) -> None:
    """The policy's inputs laid out as in training: the proprioception's order comes from
    robot.groups and the clock from the robot's cameras, which a robot config edited since (two
    groups swapped) changes without changing a size; DeployError names the difference."""
    from modpack.datasets.reader import DatasetError
    from modpack.datasets.samples import observation_spec

    try:
        mine, theirs = observation_spec(cfg), observation_spec(trained_cfg)
    except (DatasetError, OmegaConfBaseException):
        return  # the run's own checks say what is missing (a checkpoint older than a field: its size check)
    observed = {stream.split("/", 1)[1] for stream, _ in theirs.proprio if stream.count("/") == 1}
    for what, a, b in (("proprioception", _parts(mine.proprio), _parts(theirs.proprio)),
                       ("joints", _joints(cfg, observed), _joints(trained_cfg, observed)),
                       ("image inputs", _parts(mine.images), _parts(theirs.images)),
                       ("clock camera", _parts(mine.anchor), _parts(theirs.anchor)),
                       ("torque input", _parts(mine.torque), _parts(theirs.torque))):
        if a != b:
            k = next((i for i, (x, y) in enumerate(zip(a, b)) if x != y), min(len(a), len(b)))
            then, now = (b[k] if k < len(b) else "nothing"), (a[k] if k < len(a) else "nothing")
            raise DeployError(f"the checkpoint's {what} has {then} where robot {cfg.robot.name}'s config now has "
                              f"{now} (input {k + 1} of {len(b)}): deploy with the robot config it was trained with")


def _parts(value) -> list[str]:
    """A layout's inputs by name: streams (and columns) in order."""
    items = value if isinstance(value, tuple) else (value,)
    return ["/".join(v) if isinstance(v, tuple) else getattr(v, "stream", str(v)) for v in items]


def _joints(cfg, groups) -> list[str]:
    """The joints of the observed groups, group by group, in order (a joint group's state and
    command rows are in its joints' order)."""
    return [f"{g}.{j}" for g in sorted(groups) for j in (OmegaConf.select(cfg, f"robot.groups.{g}.joints") or [])]


def _first_difference(key: str, mine, theirs) -> tuple[str, object, object]:
    """The innermost key where two config values differ (policy -> policy.n_layer)."""
    if isinstance(mine, dict) and isinstance(theirs, dict):
        for k in list(theirs) + [k for k in mine if k not in theirs]:
            if mine.get(k) != theirs.get(k):
                return _first_difference(f"{key}.{k}", mine.get(k), theirs.get(k))
    return key, mine, theirs


def _short(value) -> str:
    text = str(value)
    return text if len(text) <= 60 else text[:57] + "..."


def sim_evaluation(cfg) -> bool:
    """Whether the world takes seeded resets (a simulated task): then episodes=N evaluates."""
    from modpack.recording.sim_episodes import SimEpisodes

    return SimEpisodes.wanted(cfg)


def rollouts_name(cfg) -> str:
    return str(cfg.deploy.rollouts or f"{cfg.task.name}_rollouts")


def plan_deploy(cfg, checkpoint: str, replay: Sequence[tuple[str, int]] = ()) -> list[ProcessSpec]:
    """Bridge (and its companions), the policy process, the chunk player, the recorder's
    writers and main recorder. No device module runs: the policy is the operator.
    `replay`: (episode folder, seed of its world) of each recorded episode to play back in
    turn instead of a policy (`replay.ReplayProcess`), each from its own demo-split world."""
    specs: list[ProcessSpec] = []
    if not cfg.robot.bridge.remote:
        specs.append(bridge_spec())
        backend = registry.followers.get(cfg.robot.bridge.backend)
        specs += [ProcessSpec(name, target) for name, target in backend.companions(cfg)]
    if replay:
        specs.append(ProcessSpec("policy", REPLAY_TARGET, {"replay": [str(path) for path, _ in replay]}))
    else:
        specs.append(ProcessSpec("policy", str(cfg.deploy.policy_process), {"checkpoint": checkpoint}))
    specs.append(ProcessSpec("player", PLAYER_TARGET))
    # the recorder last: its first rollout opens once the policy and the player are listening
    streams = recorded_streams(cfg) + [stream_spec(CHUNK_STREAM, ActionChunk), stream_spec(PLAYER_STREAM, PlayerState)]
    hold = float(cfg.deploy.settle_s) if cfg.deploy.stop_on_success else None
    specs += recorder_specs(cfg, streams, dataset=rollouts_name(cfg), sim_split="demo" if replay else "rollout",
                            success_hold=hold, sim_seeds=[int(seed) for _, seed in replay],
                            settle=None)  # the player ramps in from wherever the reset left the robot
    return specs
