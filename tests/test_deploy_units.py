"""Deploy's pieces in the test's process: the command layout, the action decoding (the base
back to absolute, the head pose through the neck solver), the live observation against the
recorded one, and the chunk player's phases (safe start, play, hold, halt)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from modpack.bus import keys
from modpack.bus.messages import BaseCommand, BaseState, CameraFrame, DepthFrame, JointState
from modpack.config import compose
from modpack.datasets import interpolate
from modpack.datasets.reader import Dataset
from modpack.datasets.samples import episode_samples, live_anchors, observation_spec, observe
from modpack.datasets.synthetic_episodes import write_dataset
from modpack.deploy.buffers import Snapshot
from modpack.deploy.commands import ActionDecoder, CommandLayout, DeployError
from modpack.deploy.messages import CHUNK_STREAM, PLAYER_STREAM, ActionChunk, PlayerState
from modpack.deploy.player import ChunkPlayer
from modpack.deploy.policy_process import PolicyProcess
from modpack.recording.messages import CONTROL_STREAM, EpisodeEvent
from modpack.robots.model import RobotModel
from tests.conftest import FakeBus

ARX5 = compose(["robot=arx5", "task=cloth"])


@pytest.mark.parametrize("robot", ["arx5", "rby1m"])
def test_a_command_row_splits_into_every_commanded_stream_and_joins_back(robot):
    cfg = compose([f"robot={robot}"])
    layout = CommandLayout(cfg.robot)
    row = np.arange(layout.dim, dtype=float)
    joints, grippers, base = layout.split(row)
    assert set(joints) == set(layout.groups) and base is not None and len(base) == 3
    assert all(len(joints[g]) == len(cfg.robot.groups[g].joints) for g in joints)
    assert np.array_equal(layout.join(joints, grippers, base), row)
    if robot == "arx5":  # the head pose commands the neck arm's joints
        assert "neck" in joints


def test_a_gripper_without_its_joints_is_refused():
    cfg = compose(["robot=arx5"])
    cfg.robot.action = [a for a in cfg.robot.action if a.name != "left_arm"]
    with pytest.raises(DeployError, match="gripper of left_arm but not its joints"):
        CommandLayout(cfg.robot)


@settings(max_examples=60, deadline=None)
@given(st.floats(-5, 5), st.floats(-5, 5), st.floats(-math.pi, math.pi),
       st.floats(-2, 2), st.floats(-2, 2), st.floats(-3, 3))
def test_the_relative_base_action_becomes_the_absolute_target_training_made_it_from(x, y, yaw, tx, ty, tyaw):
    decoder = ActionDecoder(ARX5, RobotModel(ARX5.robot))
    pose, target = np.array([x, y, yaw]), np.array([[tx, ty, tyaw]])
    relative = interpolate.relative_se2(target, pose)
    actions = np.zeros((1, decoder.action_dim))
    actions[:, 0:3] = relative
    home = {g: RobotModel(ARX5.robot).groups[g].home for g in decoder.layout.groups}
    actions[:, 3:12] = _head_action(decoder, home["neck"])
    rows = decoder.commands(actions, pose, home)
    base = rows[0, decoder.layout.slot("base", "base").at]
    assert np.allclose(base[:2], target[0, :2], atol=1e-9)
    assert abs(interpolate.wrap(base[2] - interpolate.wrap(tyaw))) < 1e-9


def _head_action(decoder, q_neck):
    from modpack.modules.head.mapping import xyz_rot6d

    return xyz_rot6d(decoder.neck.camera_pose(np.asarray(q_neck, float)))


def test_a_head_pose_action_goes_through_the_neck_solver_to_the_joints_that_reach_it():
    model = RobotModel(ARX5.robot)
    decoder = ActionDecoder(ARX5, model)
    measured = {g: model.groups[g].home.copy() for g in decoder.layout.groups}
    wanted = measured["neck"] + np.array([0.3, 0.2, -0.2, 0.1, 0.15, -0.1])
    actions = np.zeros((2, decoder.action_dim))
    actions[:, 3:12] = _head_action(decoder, wanted)
    rows = decoder.commands(actions, np.zeros(3), measured)
    q = rows[1, decoder.layout.slot("joints", "neck").at]
    reached = decoder.neck.camera_pose(q)
    target = decoder.neck.camera_pose(wanted)
    assert np.linalg.norm(reached.translation - target.translation) < 2e-3
    assert np.linalg.norm(reached.rotation - target.rotation) < 1e-2


def test_a_wrong_action_width_is_one_line():
    decoder = ActionDecoder(ARX5, RobotModel(ARX5.robot))
    with pytest.raises(DeployError, match="K x 26"):
        decoder.commands(np.zeros((4, 7)), np.zeros(3), {})


# -- the live observation is the recorded one ------------------------------------------------
@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    cfg = compose(["robot=arx5", "task=cloth", "task.use_torque=true", "task.cameras=[head,left_wrist]", "policy.use_depth=true"])
    path = write_dataset(tmp_path_factory.mktemp("deploy") / "cloth", cfg, episodes=1, seconds=3.0)
    return cfg, Dataset(path).episodes()[0]


@pytest.mark.parametrize("anchor", ["state", "command"])
def test_observations_built_from_live_buffers_equal_those_training_reads_from_disk(recorded, anchor):
    cfg, ep = recorded
    if anchor == "command":  # the base action's reference: the cmd/base the player sent, as recorded
        cfg = cfg.copy()
        cfg.policy.base_anchor = "command"
    spec = observation_spec(cfg)
    samples = episode_samples(ep, spec)
    streams = {s for s, _ in spec.proprio} | {i.stream for i in spec.images} | set(spec.torque) | {keys.BASE_STATE, keys.BASE_COMMAND}
    for i in (3, 12, len(samples) - 2):
        now = samples.anchors[i] + 0.001
        snaps = {}
        for stream in streams:  # what had arrived by `now`, as deploy's buffers hold it
            columns = [c for c in ("position", "gripper", "effort", "pose", "x", "y", "yaw") if c in ep.groups[stream]] if "camera" not in stream else []
            data = ep.read(stream, ["t", "recv", *columns])
            rows = [(data["t"][k], data["recv"][k], {c: data[c][k] for c in columns}) for k in range(len(data["t"]))]
            snaps[stream] = Snapshot(rows)
        clocks = {s: snap.clock() for s, snap in snaps.items()}
        arrived = {s: clocks[s] <= now for s in clocks}
        snaps = {s: Snapshot([r for r, keep in zip(snap.rows, arrived[s]) if keep]) for s, snap in snaps.items()}
        clocks = {s: snap.clock() for s, snap in snaps.items()}
        rows = np.clip(np.arange(i - spec.n_obs_steps + 1, i + 1), 0, None)
        live = observe(spec, clocks, lambda s, c: snaps[s].column(c), samples.anchors[rows])
        expected = samples.sample(i, spec.n_obs_steps, spec.horizon)
        assert np.array_equal(live.proprio, expected["proprio"])
        assert np.array_equal(live.torque, expected["torque"]) and live.torque.size
        for name, index in expected["frames"].items():
            assert np.array_equal(live.frames[name], index), name
        assert np.allclose(live.base_pose[-1], samples.base_pose[i])


class _StayPolicy(PolicyProcess):
    """No network: every chunk says "stay" (the base action zero: the anchor pose itself)."""

    def load(self) -> None:
        pass

    def observation(self):
        _, anchors, seen, measured = self.observed()
        return None, float(anchors[-1]), seen.base_pose[-1], measured

    def infer(self, obs, p):
        actions = np.zeros((self.spec.horizon, self.spec.action_dim))
        actions[:, 6:12] = [1, 0, 0, 0, 1, 0]  # the head pose's rotation: identity (rot6d)
        return actions


def _feed(proc) -> None:
    """One fresh row into every buffer the policy process waits for."""
    for stream, buf in proc.buffers.items():
        if stream.startswith("camera/"):
            msg = (DepthFrame(capture_stamp=time.monotonic(), depth=np.zeros((4, 4), np.uint16)) if stream.endswith("/depth")
                   else CameraFrame(capture_stamp=time.monotonic(), image=np.zeros((4, 4, 3), np.uint8)))
        elif stream == keys.BASE_STATE:
            msg = BaseState(pose=np.array([1.0, 2.0, 0.3]), velocity=np.zeros(3))
        else:
            n = len(proc.cfg.robot.groups[stream.split("/", 1)[1]].joints)
            msg = JointState(position=np.zeros(n), velocity=np.zeros(n), effort=np.zeros(n), gripper=np.array([0.05]))
        msg.stamp = time.monotonic()
        buf.add(msg)


def test_the_command_anchor_needs_no_command_to_start_then_decodes_from_the_one_sent():
    """policy.base_anchor=command: the player's cmd/base is buffered but never waited for or
    stale (nothing is commanded before the first chunk: the measured pose stands in); once the
    player has commanded the base, a chunk's base target is taken from that command."""
    cfg = compose(["robot=arx5", "task=cloth", "policy.base_anchor=command"])
    proc = _StayPolicy(cfg, FakeBus(), "policy")
    proc.setup()
    assert keys.BASE_COMMAND in proc.commanded and keys.BASE_COMMAND not in proc.buffers
    base = CommandLayout(cfg.robot).slot("base", "base").at

    def answer(request):
        proc.player = PlayerState(episode="episode_000001", phase="playing", request=request, need_by=0.0,
                                  holds=0, chunks=request, reason="")
        if request == 0:
            proc.step(time.monotonic())  # the episode opens: every buffer starts empty
            assert not proc.bus.put.get(CHUNK_STREAM)  # waiting for the observed streams' first rows
        _feed(proc)
        proc.step(time.monotonic())
        chunk = proc.bus.put[CHUNK_STREAM][-1]
        assert chunk.request == request and chunk.stop == "", chunk.stop
        return np.asarray(chunk.commands)[0, base]

    assert np.allclose(answer(0), [1.0, 2.0, 0.3])  # the measured pose: nothing commanded yet
    sent = BaseCommand(x=1.5, y=2.5, yaw=0.4)
    sent.stamp = time.monotonic()
    proc.commanded[keys.BASE_COMMAND].add(sent)
    assert np.allclose(answer(1), [1.5, 2.5, 0.4])  # the target commanded, not the pose measured
    measured = _StayPolicy(compose(["robot=arx5", "task=cloth"]), FakeBus(), "policy")
    measured.setup()
    assert not measured.commanded  # the paper's anchor buffers no command


def test_live_anchors_end_at_the_newest_frame_and_keep_the_training_spacing():
    frames = np.arange(0, 3.0, 1 / 30)  # a 30 Hz camera
    anchors = live_anchors(frames, 10.0, 3)
    assert anchors[-1] == frames[-1]
    assert np.allclose(np.diff(anchors), 0.1, atol=1 / 30 + 1e-9)
    early = live_anchors(frames[:2], 10.0, 3)  # less history than asked: padded with the oldest
    assert list(early) == [frames[0], frames[0], frames[1]]


# -- the chunk player ------------------------------------------------------------------------
def _player(**deploy):
    cfg = compose(["robot=arx5", "task=cloth", *[f"deploy.{k}={v}" for k, v in deploy.items()]])
    bus = FakeBus()
    player = ChunkPlayer(cfg, bus, "player")
    player.setup()
    model = RobotModel(cfg.robot)
    for g in player.layout.groups:
        grip = np.array([0.02]) if cfg.robot.groups[g].gripper is not None else np.zeros(0)
        bus.subs[keys.state_stream(g)].latest = JointState(position=model.groups[g].home.copy(), velocity=np.zeros(6),
                                                           effort=np.zeros(6), gripper=grip)
    bus.subs[keys.BASE_STATE].latest = BaseState(pose=np.zeros(3), velocity=np.zeros(3))
    return player, bus


def _fresh(player, now):
    for stream in [keys.state_stream(g) for g in player.layout.groups] + [keys.BASE_STATE]:
        player.arrivals[stream] = now


def _chunk(player, rows, t_obs, request, execute=8, episode="episode_000001"):
    return ActionChunk(episode=episode, request=request, t_obs=t_obs, dt=0.1, execute=execute,
                       commands=np.asarray(rows, float), inference_ms=1.0, stop="")


def _sent(bus):
    return bus.put.get(keys.command_stream("left_arm"), [])


def test_the_player_ramps_in_plays_the_chunk_on_its_clock_then_holds_its_last_row():
    player, bus = _player(min_ramp_s=1.0, ramp_speed=0.5, blend_s=0.0)
    start = player._measured()
    player.events.append(EpisodeEvent(action="open", episode="episode_000001", path="", since=0.0, until=0.0))
    _fresh(player, 0.0)
    player.step(0.0)
    assert player.phase == "starting" and not _sent(bus)  # nothing is sent before the first chunk
    first = np.tile(start, (16, 1))
    left = player.layout.slot("joints", "left_arm").at
    first[:, left] += 0.2
    player.chunks.append(_chunk(player, first, t_obs=0.0, request=player.request))
    for k in range(0, 101):  # 1 s ramp at 100 Hz
        now = 0.01 * k
        _fresh(player, now)
        player.step(now)
    sent = np.array([m.position for m in _sent(bus)])
    assert np.allclose(sent[0], start[left], atol=1e-3)  # from where the robot is
    assert np.allclose(sent[-1], first[0, left], atol=1e-9)  # to the first action
    assert np.all(np.abs(np.diff(sent, axis=0)) <= 0.2 * math.pi / 2 / 100 + 1e-9)  # a cosine ramp, never a jump
    assert player.phase == "holding"
    # the next chunk: a slope in time, played on its own clock, then held
    second = np.tile(first[0], (16, 1))
    second[:, left] += (np.arange(16) * 0.01)[:, None]
    player.chunks.append(_chunk(player, second, t_obs=1.0, request=player.request, execute=8))
    for k in range(101, 230):
        now = 0.01 * k
        _fresh(player, now)
        player.step(now)
    sent = np.array([m.position for m in _sent(bus)])
    played = sent[-129:]
    assert np.allclose(played[30, 0], second[0, left][0] + 0.01 * (0.31 / 0.1), atol=1e-6)  # row time 1.31 s
    assert np.allclose(played[-1], second[7, left], atol=1e-9)  # the 8th row (execute) is the last played
    assert np.array_equal(played[-1], played[-20])  # then held: a steady command
    assert player.phase == "holding" and player.holds == 1
    state = bus.put[PLAYER_STREAM][-1]
    assert state.request == player.request and state.need_by == pytest.approx(1.7)


def _open(player):
    player.events.append(EpisodeEvent(action="open", episode="episode_000001", path="", since=0.0, until=0.0))
    _fresh(player, 0.0)
    player.step(0.0)


def _run(player, ticks):
    for k in ticks:  # 100 Hz, the state fresh at every tick
        _fresh(player, 0.01 * k)
        player.step(0.01 * k)


def _ramped_in(player, ticks: int) -> np.ndarray:
    """Open an episode, give the first chunk (the measured pose), run `ticks`; the pose."""
    _open(player)
    start = player._measured()
    player.chunks.append(_chunk(player, np.tile(start, (16, 1)), 0.0, player.request))
    _run(player, range(ticks))
    return start


def test_a_non_finite_action_halts_the_player_and_stops_the_episode_as_a_failure():
    player, bus = _player(min_ramp_s=0.1)
    start = _ramped_in(player, 30)
    bad = np.tile(start, (16, 1))
    bad[3, 0] = np.nan
    player.chunks.append(_chunk(player, bad, 0.3, player.request))
    before = len(_sent(bus))
    _run(player, range(30, 60))
    assert player.phase == "halted" and "non-finite" in player.reason
    assert len(_sent(bus)) == before  # nothing more is sent: the bridge holds the robot
    assert [(c.command, c.outcome) for c in bus.put[CONTROL_STREAM]] == [("stop", "failure")]


def test_a_stale_state_stream_halts_the_player():
    player, bus = _player(min_ramp_s=0.1, max_observation_age=0.3)
    player.events.append(EpisodeEvent(action="open", episode="episode_000001", path="", since=0.0, until=0.0))
    _fresh(player, 0.0)
    player.step(0.0)
    player.chunks.append(_chunk(player, np.tile(player._measured(), (16, 1)), 0.0, player.request))
    for k in range(50):
        now = 0.01 * k
        _fresh(player, min(now, 0.1))  # the state stops arriving at 0.1 s
        player.step(now)
    assert player.phase == "halted" and "stale observation: state/" in player.reason


def test_a_chunk_for_another_episode_or_an_answered_request_is_ignored():
    player, bus = _player()
    player.events.append(EpisodeEvent(action="open", episode="episode_000002", path="", since=0.0, until=0.0))
    _fresh(player, 0.0)
    player.step(0.0)
    rows = np.tile(player._measured(), (16, 1))
    player.chunks.append(_chunk(player, rows, 0.0, player.request, episode="episode_000001"))
    player.chunks.append(_chunk(player, rows, 0.0, player.request - 1, episode="episode_000002"))
    player.step(0.01)
    assert player.phase == "starting" and not _sent(bus)


def test_a_new_chunk_takes_over_by_a_blend_not_a_jump():
    player, bus = _player(min_ramp_s=0.1, blend_s=0.2)
    start = _ramped_in(player, 20)
    jumped = np.tile(start, (16, 1))
    left = player.layout.slot("joints", "left_arm").at
    jumped[:, left] += 1.0  # a chunk 1 rad away from what plays
    player.chunks.append(_chunk(player, jumped, 0.2, player.request))
    _run(player, range(20, 60))
    sent = np.array([m.position for m in _sent(bus)])
    steps = np.abs(np.diff(sent, axis=0)).max()
    assert steps <= 1.0 / (0.2 * 100) + 1e-9  # spread over the 20 ticks of the blend
    assert np.allclose(sent[-1], jumped[0, left])


# -- the evaluation ---------------------------------------------------------------------------
def test_the_evaluation_counts_each_scenario_by_the_tasks_verdict_in_the_tables_order(tmp_path):
    from modpack.datasets.synthetic_episodes import write_episode
    from modpack.deploy.evaluation import evaluate, write
    from modpack.recording import layout
    from modpack.tasks.cloth import ClothTask

    cfg = compose(["robot=arx5", "task=cloth"])
    dataset = tmp_path / "cloth_rollouts"
    layout.open_dataset(dataset, "cloth")
    verdicts = [("pink", "left", True), ("blue", "right", False), ("pink", "left", False), (None, None, None)]
    names = []
    for seed, (cloth, basket, success) in enumerate(verdicts):
        path = write_episode(dataset, cfg, 0.5, seed, outcome="failure", width=16, height=12)
        sim = {} if cloth is None else {"sim": {"seed": seed, "split": "rollout", "success": success,
                                                "scenario": {"cloth": cloth, "basket": basket}}}
        layout.update_episode_attrs(path, {"stopped_by": "duration reached", **sim})
        names.append(path.name)
    order = [s.as_dict() for s in ClothTask.rollout_split]
    result = evaluate(dataset, names, "cloth", "ckpt.pt", order)
    rows = {r["label"]: (r["success"], r["total"]) for r in result["by_scenario"]}
    assert rows == {"cloth=pink, basket=left": (1, 2), "cloth=blue, basket=right": (0, 1)}
    assert [r["label"] for r in result["by_scenario"]] == ["cloth=pink, basket=left", "cloth=blue, basket=right"]
    # the last rollout had no task check and nobody judged it: listed, not counted
    assert (result["success"], result["total"], result["unjudged"]) == (1, 3, 1)
    json_path, png = write(result, tmp_path / "eval")
    assert json_path.is_file() and png.stat().st_size > 1000


# -- the config deploy runs with --------------------------------------------------------------
def test_deploy_takes_what_the_policy_was_trained_on_and_refuses_an_override_against_it():
    from modpack.deploy.plan import adopt_trained

    trained = compose(["robot=arx5", "task=cloth", "task.cameras=[head]", "policy.n_layer=2"])
    cfg = compose(["robot=arx5", "task=cloth"])
    adopt_trained(cfg, trained, [])
    assert list(cfg.task.cameras) == ["head"] and cfg.policy.n_layer == 2  # unnamed: the checkpoint's
    user = ["policy.n_layer=5"]
    with pytest.raises(DeployError, match=r"trained with policy.n_layer=2; this run sets 5"):
        adopt_trained(compose(["robot=arx5", "task=cloth", *user]), trained, user)
    user = ["task.cameras=[head]"]  # the same value as trained: no contradiction
    adopt_trained(compose(["robot=arx5", "task=cloth", *user]), trained, user)


def test_deploy_refuses_a_robot_config_that_lays_the_observation_out_otherwise():
    """The checkpoint holds the proprioception's size, not its order: a robot config whose
    groups were reordered since training fed the policy left for right without an error."""
    from omegaconf import OmegaConf

    from modpack.deploy.plan import adopt_trained

    trained = OmegaConf.create(OmegaConf.to_container(compose(["robot=arx5", "task=cloth"])))
    groups = OmegaConf.to_container(trained.robot.groups)
    order = list(groups)
    left, right = order.index("left_arm"), order.index("right_arm")
    order[left], order[right] = order[right], order[left]
    trained.robot.groups = OmegaConf.create({name: groups[name] for name in order})
    with pytest.raises(DeployError, match=r"proprioception has state/right_arm/position where robot arx5's config now has state/left_arm/position"):
        adopt_trained(compose(["robot=arx5", "task=cloth"]), trained, [])
    adopt_trained(compose(["robot=arx5", "task=cloth"]), compose(["robot=arx5", "task=cloth"]), [])  # the same layout
    trained = OmegaConf.create(OmegaConf.to_container(compose(["robot=arx5", "task=cloth"])))
    joints = list(trained.robot.groups.left_arm.joints)
    trained.robot.groups.left_arm.joints = [joints[1], joints[0], *joints[2:]]
    with pytest.raises(DeployError, match=rf"joints has left_arm.{joints[1]} where .* now has left_arm.{joints[0]}"):
        adopt_trained(compose(["robot=arx5", "task=cloth"]), trained, [])


def test_deploy_may_sample_in_fewer_ddim_steps_than_training():
    from modpack.deploy.plan import adopt_trained

    trained = compose(["robot=arx5", "task=cloth", "policy.num_inference_steps=16", "policy.batch_size=32"])
    user = ["policy.num_inference_steps=4"]
    cfg = compose(["robot=arx5", "task=cloth", *user])
    adopt_trained(cfg, trained, user)
    # and the rest of the policy is the checkpoint's (choosing the DDIM steps overrides no other
    # policy field: it was refused as one when training had set any)
    assert cfg.policy.num_inference_steps == 4 and cfg.policy.batch_size == 32


def test_a_checkpoint_from_before_a_policy_field_existed_deploys_with_that_fields_default():
    """A checkpoint trained before policy.base_anchor existed holds no such key: it was trained
    with what the default still is (the measured anchor), not against an override."""
    from omegaconf import OmegaConf

    from modpack.deploy.plan import adopt_trained

    trained = OmegaConf.create(OmegaConf.to_container(compose(["robot=arx5", "task=cloth"])))
    del trained.policy["base_anchor"]
    user = ["policy.num_inference_steps=4"]  # a policy.* override deploy allows
    cfg = compose(["robot=arx5", "task=cloth", *user])
    adopt_trained(cfg, trained, user)
    assert cfg.policy.base_anchor == "state" and cfg.policy.num_inference_steps == 4
    commanded = OmegaConf.create(OmegaConf.to_container(compose(["robot=arx5", "task=cloth", "policy.base_anchor=command"])))
    cfg = compose(["robot=arx5", "task=cloth", *user])
    adopt_trained(cfg, commanded, user)
    assert cfg.policy.base_anchor == "command"  # taken from the checkpoint
    against = ["policy.base_anchor=state"]
    with pytest.raises(DeployError, match="policy.base_anchor=command"):
        adopt_trained(compose(["robot=arx5", "task=cloth", *against]), commanded, against)
