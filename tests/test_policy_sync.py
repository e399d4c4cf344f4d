"""Training samples synchronised to the head camera: interpolation checked against values
computed by hand (SLERP across the quaternion double cover included), observations that never
read a sample captured after their anchor, the base action relative to the base, padding."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from modpack.config import compose
from modpack.datasets import interpolate
from modpack.datasets.reader import Dataset, DatasetError
from modpack.datasets.samples import anchor_times, episode_samples, observation_spec
from modpack.datasets.synthetic_episodes import write_dataset


def test_linear_is_the_hand_computed_value():
    t = np.array([0.0, 1.0, 3.0])
    v = np.array([[0.0, 10.0], [2.0, 20.0], [6.0, 0.0]])
    out = interpolate.linear(t, v, np.array([0.25, 2.0, -1.0, 5.0]))
    assert np.allclose(out, [[0.5, 12.5], [4.0, 10.0], [0.0, 10.0], [6.0, 0.0]])


def test_slerp_takes_the_short_arc_across_the_double_cover():
    # 170 deg and -170 deg about z are 20 deg apart; their quaternions are given with opposite
    # signs (q and -q are the same rotation), so a component-wise blend would swing the long way
    a = Rotation.from_euler("z", 170, degrees=True)
    b = Rotation.from_quat(-Rotation.from_euler("z", -170, degrees=True).as_quat())
    mid = interpolate.slerp(np.array([0.0, 1.0]), Rotation.concatenate([a, b]), np.array([0.5]))
    assert np.allclose(abs(mid.as_euler("zyx", degrees=True)[0, 0]), 180.0, atol=1e-6)
    quarter = interpolate.slerp(np.array([0.0, 1.0]), Rotation.concatenate([a, b]), np.array([0.25]))
    assert np.isclose(quarter.as_euler("zyx", degrees=True)[0, 0], 175.0, atol=1e-6)


def test_xyz_rot6d_interpolates_position_linearly_and_rotation_by_slerp():
    R0, R1 = np.eye(3), Rotation.from_euler("x", 90, degrees=True).as_matrix()
    v = np.array([np.r_[[0.0, 0.0, 1.0], interpolate.rot6d_from_matrices(R0)[0]],
                  np.r_[[1.0, 2.0, 1.0], interpolate.rot6d_from_matrices(R1)[0]]])
    out = interpolate.xyz_rot6d(np.array([0.0, 2.0]), v, np.array([0.5]))[0]
    assert np.allclose(out[:3], [0.25, 0.5, 1.0])
    c, s = np.cos(np.radians(22.5)), np.sin(np.radians(22.5))  # a quarter of the way: 22.5 deg about x
    assert np.allclose(out[3:], [1, 0, 0, 0, c, s], atol=1e-9)


def test_se2_heading_crosses_pi_the_short_way():
    v = np.array([[0.0, 0.0, np.radians(170)], [1.0, 0.0, np.radians(-170)]])
    out = interpolate.se2(np.array([0.0, 1.0]), v, np.array([0.5]))[0]
    assert np.allclose(out[:2], [0.5, 0.0]) and np.isclose(abs(out[2]), np.pi)


def test_relative_base_is_the_target_in_the_base_frame():
    ref = np.array([1.0, 2.0, np.pi / 2])  # base at (1, 2) facing +y
    target = np.array([[1.0, 3.0, np.pi / 2], [0.0, 2.0, np.pi]])  # 1 m ahead of it; 1 m to its left, turned
    rel = interpolate.relative_se2(target, ref)
    assert np.allclose(rel[0], [1.0, 0.0, 0.0]) and np.allclose(rel[1], [0.0, 1.0, np.pi / 2])
    back = interpolate.absolute_se2(rel, ref)
    assert np.allclose(back[:, :2], target[:, :2]) and np.allclose(np.cos(back[:, 2] - target[:, 2]), 1.0)


@given(st.lists(st.floats(0, 100, allow_nan=False), min_size=1, max_size=30, unique=True), st.floats(-5, 105))
@settings(max_examples=200, deadline=None)
def test_preceding_never_reads_a_later_sample(stamps, query):
    t = np.sort(np.asarray(stamps))
    out = interpolate.preceding(t, t[:, None], np.array([query]))[0, 0]
    assert out <= query or out == t[0]


def test_anchors_are_head_frames_downsampled():
    frames = 10.0 + np.arange(0, 91) / 30.0  # 3 s at 30 Hz
    a = anchor_times(frames, 10.0, start=10.05)
    assert set(a) <= set(frames) and a[0] >= 10.05
    assert np.allclose(np.diff(a), 0.1, atol=1 / 30 + 1e-9)


@pytest.fixture(scope="module")
def episode(tmp_path_factory):
    cfg = compose(["robot=arx5", "task=cloth"])
    path = write_dataset(tmp_path_factory.mktemp("ds") / "cloth", cfg, episodes=1, seconds=2.5)
    return cfg, Dataset(path).episodes()[0]


def test_observations_come_from_at_or_before_each_anchor(episode):
    cfg, ep = episode
    spec = observation_spec(cfg)
    s = episode_samples(ep, spec)
    from modpack.datasets.sync import read_times

    for image in spec.images:  # every observed frame was captured at or before its anchor
        times = read_times(ep, image.stream)
        assert np.all(times[s.frames[image.name]] <= s.anchors + 1e-12)
    head = read_times(ep, "camera/head")
    assert set(s.anchors) <= set(head)  # anchors are head-camera stamps
    left = read_times(ep, "state/left_arm")
    pos = ep.read("state/left_arm", ["position"])["position"]
    for k in (0, len(s) // 2, len(s) - 1):  # the proprio row is the last state at or before the anchor
        j = np.searchsorted(left, s.anchors[k], side="right") - 1
        assert np.allclose(s.proprio[k, :6], pos[j]) and left[j] <= s.anchors[k]


def test_actions_are_the_commands_interpolated_at_the_anchors(episode):
    cfg, ep = episode
    spec = observation_spec(cfg)
    s = episode_samples(ep, spec)
    from modpack.datasets.sync import read_times

    t = read_times(ep, "cmd/left_arm")
    cmd = ep.read("cmd/left_arm", ["position"])["position"]
    k = len(s) // 2
    j = np.searchsorted(t, s.anchors[k]) - 1
    w = (s.anchors[k] - t[j]) / (t[j + 1] - t[j])
    names = [a.name for a in spec.actions]
    at = sum(a.dim for a in spec.actions[: names.index("left_arm")])
    assert np.allclose(s.actions[k, 0, at:at + 6], (1 - w) * cmd[j] + w * cmd[j + 1])
    assert spec.action_dim == 26


def test_a_chunk_is_the_commands_one_step_apart_from_its_anchor_across_a_camera_stall(tmp_path):
    """Deploy plays a chunk's row k at t_obs + k / rate_hz. The rows were the commands at the
    next anchors: across a 0.5 s stall of the head camera, one step of the chunk spanned the
    whole gap, and a policy would learn that motion five times too fast."""
    cfg = compose(["robot=arx5", "task=cloth"])
    path = write_dataset(tmp_path / "cloth", cfg, episodes=1, seconds=3.0, camera_gap=(1.0, 1.5))
    ep = Dataset(path).episodes()[0]
    spec = observation_spec(cfg)
    s = episode_samples(ep, spec)
    from modpack.datasets.sync import read_times

    k = int(np.argmax(np.diff(s.anchors)))  # the anchor before the stall
    assert s.anchors[k + 1] - s.anchors[k] > 0.45
    t = read_times(ep, "cmd/left_arm")
    cmd = ep.read("cmd/left_arm", ["position"])["position"]
    names = [a.name for a in spec.actions]
    at = sum(a.dim for a in spec.actions[: names.index("left_arm")])
    chunk = s.sample(k, 2, spec.horizon)["action"][:, at:at + 6]
    want = np.stack([np.interp(s.anchors[k] + np.arange(spec.horizon) / spec.rate_hz, t, cmd[:, j]) for j in range(6)], axis=1)
    assert np.allclose(chunk, want, atol=1e-6)
    at_next_anchor = np.array([np.interp(s.anchors[k + 1], t, cmd[:, j]) for j in range(6)])
    assert not np.allclose(chunk[1], at_next_anchor, atol=1e-3)


def test_samples_end_where_the_first_observed_stream_ends():
    """A stream cut short (its writer died 30 s into a 100 s episode) would otherwise repeat its
    last sample at every later anchor: proprioception frozen against a moving camera."""
    from modpack.datasets.samples import observed_span

    clocks = {"camera/head": np.arange(0.0, 100.0, 1 / 30), "state/left_arm": np.arange(0.5, 30.0, 0.002),
              "state/base": np.arange(0.2, 100.0, 0.01), "cmd/left_arm": np.arange(0.0, 100.0, 0.002)}
    start, stop = observed_span(clocks, {"camera/head", "state/left_arm", "state/base"})
    assert start == 0.5 and np.isclose(stop, clocks["state/left_arm"][-1])


def test_an_episode_whose_state_stream_was_cut_short_samples_only_while_it_ran(tmp_path):
    import zarr

    cfg = compose(["robot=arx5", "task=cloth"])
    path = write_dataset(tmp_path / "cloth", cfg, episodes=1, seconds=3.0)
    ep = Dataset(path).episodes()[0]
    from modpack.datasets.sync import read_times

    whole = episode_samples(ep, observation_spec(cfg))
    group = zarr.open_group(str(ep.path / "state" / "left_arm"), mode="r+")
    group.attrs["rows"] = 150  # its writer died 1.5 s in (100 Hz): the rows after are not data
    ep = Dataset(path).episodes()[0]
    cut = episode_samples(ep, observation_spec(cfg))
    last = read_times(ep, "state/left_arm")[-1]
    assert cut.anchors[-1] <= last < whole.anchors[-1] and len(cut) < len(whole)


def test_a_sample_pads_its_edges_and_makes_the_base_relative(episode):
    cfg, ep = episode
    spec = observation_spec(cfg)
    s = episode_samples(ep, spec)
    first = s.sample(0, 2, 16)
    assert list(first["obs_rows"]) == [0, 0]
    last = s.sample(len(s) - 1, 2, 16)
    assert np.allclose(last["action"][-1], last["action"][0])  # the last command holds past the last anchor
    k = 2
    assert k + 16 <= len(s)
    mid = s.sample(k, 2, 16)
    rel = interpolate.relative_se2(s.actions[k, :, :3], s.base_pose[k])
    assert np.allclose(mid["action"][:, :3], rel, atol=1e-6)
    assert np.allclose(mid["action"][:, 3:], s.actions[k, :, 3:], atol=1e-6)  # the rest absolute


def test_a_row_that_is_not_finite_is_named_not_trained_on(tmp_path):
    """A field that changes shape mid-episode is stored as NaN in that row; one NaN made the
    normaliser's range, and every loss after it, NaN."""
    import zarr

    cfg = compose(["robot=arx5", "task=cloth"])
    path = write_dataset(tmp_path / "cloth", cfg, episodes=1, seconds=2.0)
    ep = Dataset(path).episodes()[0]
    position = zarr.open_array(str(ep.path / "state" / "left_arm" / "position"), mode="r+")
    position[90:130] = np.nan  # (0.4 s: some anchors read it)
    with pytest.raises(DatasetError, match=f"{ep.name}: its proprioception holds values that are not finite"):
        episode_samples(Dataset(path).episodes()[0], observation_spec(cfg))


def test_a_missing_stream_is_named(episode, tmp_path):
    cfg, ep = episode
    spec = observation_spec(compose(["robot=arx5", "task=box", "task.cameras=[head]"]))
    assert spec.torque  # box observes the arms' effort history
    with pytest.raises(DatasetError, match="task.cameras names 'head_left'"):
        observation_spec(compose(["robot=arx5", "task=box"]))
    bad = compose(["robot=rby1m", "task=box"])
    with pytest.raises(DatasetError, match="camera/head_left"):
        episode_samples(ep, observation_spec(bad))


@given(st.lists(st.floats(0, 100, allow_nan=False), min_size=1, max_size=40))
@settings(max_examples=200, deadline=None)
def test_increasing_always_returns_rising_times(stamps):
    """A stamp that goes back (a sender restarted) left later samples out of order: [0, 1, 0.5,
    0.7, 2] kept 0.7 after 1, and np.interp read garbage from it."""
    t = np.asarray(stamps)
    kept, values = interpolate.increasing(t, np.arange(len(t)))
    assert np.all(np.diff(kept) > 0) and np.array_equal(kept, t[values])
    assert kept[-1] == t.max() and kept[0] == t[0]


def test_a_repeated_stamp_is_not_an_error():
    t = np.array([0.0, 1.0, 1.0, 2.0])
    v = np.array([[0.0], [1.0], [5.0], [2.0]])
    assert np.allclose(interpolate.linear(t, v, np.array([1.5])), [[1.5]])
    rot = Rotation.from_euler("z", [[0], [10], [10], [20]], degrees=True)
    assert np.isclose(interpolate.slerp(t, rot, np.array([1.5])).as_euler("zyx", degrees=True)[0, 0], 15.0)


def test_the_command_anchor_takes_the_base_target_last_commanded_at_each_anchor(episode):
    """policy.base_anchor=command: the base action is relative to the cmd/base row at or before
    each anchor (the synthetic base lags its command, so the measured pose is another one)."""
    cfg, ep = episode
    from modpack.datasets.sync import read_times

    measured = episode_samples(ep, observation_spec(cfg))
    spec = observation_spec(compose(["robot=arx5", "task=cloth", "policy.base_anchor=command"]))
    s = episode_samples(ep, spec)
    t = read_times(ep, "cmd/base")
    cmd = ep.read("cmd/base", ["x", "y", "yaw"])
    for k in (0, len(s) // 2, len(s) - 1):
        j = np.searchsorted(t, s.anchors[k], side="right") - 1
        assert j >= 0 and t[j] <= s.anchors[k]
        assert np.allclose(s.base_pose[k], [cmd["x"][j], cmd["y"][j], cmd["yaw"][j]])
    assert np.abs(s.base_pose - measured.base_pose).max() > 1e-3  # not the measured pose
    assert np.array_equal(s.actions, measured.actions)  # the targets themselves are the same
    k = 2
    rel = interpolate.relative_se2(s.actions[k, :, :3], s.base_pose[k])
    assert np.allclose(s.sample(k, 2, 16)["action"][:, :3], rel, atol=1e-6)


def test_before_the_first_base_command_the_measured_pose_stands_in():
    from modpack.datasets.samples import commanded_base

    columns = {"x": np.array([1.0, 2.0]), "y": np.array([10.0, 20.0]), "yaw": np.array([0.1, 0.2])}
    measured = np.array([[7.0, 7.0, 0.7]] * 3)
    out = commanded_base(np.array([1.0, 2.0]), lambda stream, c: columns[c], np.array([0.5, 1.5, 2.5]), measured)
    assert np.allclose(out, [[7.0, 7.0, 0.7], [1.0, 10.0, 0.1], [2.0, 20.0, 0.2]])
    none = commanded_base(np.zeros(0), lambda stream, c: np.zeros(0), np.array([0.5]), measured[:1])
    assert np.allclose(none, measured[:1])  # nothing commanded yet (a deploy's first chunk)


def test_a_base_anchor_that_is_neither_is_one_line():
    from modpack.config.compose import ConfigError

    with pytest.raises(ConfigError, match="policy.base_anchor"):
        compose(["robot=arx5", "task=cloth", "policy.base_anchor=odometry"])
