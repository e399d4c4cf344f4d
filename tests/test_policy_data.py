"""Which episodes training reads: committed ones whose outcome policy.outcomes takes, also in a
resumed run's split."""

from __future__ import annotations

import pytest

from modpack.config import compose
from modpack.datasets.reader import Dataset
from modpack.datasets.synthetic_episodes import write_dataset
from modpack.policy.data import TrainingData
from modpack.policy.errors import PolicyError
from modpack.recording import layout

CFG = ["robot=arx5", "task=cloth", "task.cameras=[head]", "policy.use_depth=false"]


@pytest.fixture()
def dataset(tmp_path):
    path = tmp_path / "cloth"
    write_dataset(path, compose(CFG), episodes=3, seconds=1.5)
    return path


def _names(split):
    return sorted(s.name for s in split)


def test_a_resumed_run_leaves_out_an_episode_discarded_since(dataset):
    first, second, third = [ep.name for ep in Dataset(dataset).episodes()]
    split = {"train": [first, second], "val": [third]}
    cfg = compose(CFG)
    assert _names(TrainingData(dataset, cfg, split=split).split.train) == [first, second]
    layout.update_episode_attrs(Dataset(dataset).episode(second).path, {"outcome": "discard"})
    data = TrainingData(dataset, cfg, split=split)
    assert _names(data.split.train) == [first] and _names(data.split.val) == [third]
    assert data.relabelled == [f"{second} (discard)"]
    layout.update_episode_attrs(Dataset(dataset).episode(first).path, {"outcome": "failure"})
    with pytest.raises(PolicyError, match="every training episode of the resumed run"):
        TrainingData(dataset, cfg, split=split)


def test_a_fresh_split_takes_only_the_outcomes_asked_for(dataset):
    names = [ep.name for ep in Dataset(dataset).episodes()]
    layout.update_episode_attrs(Dataset(dataset).episode(names[0]).path, {"outcome": "failure"})
    data = TrainingData(dataset, compose(CFG + ["policy.val_fraction=0"]))
    assert _names(data.split.train + data.split.val) == names[1:] and data.relabelled == []


def test_no_training_sample_spans_an_odometry_jump_of_the_recorded_base(tmp_path):
    """A relocalisation moves the odometry frame: a chunk across it is made relative to a base
    pose in one frame and commands targets in the other, a label that walks the robot by the
    jump. Samples whose observation history or chunk spans a jump are left out, the rest kept."""
    import numpy as np
    import zarr

    from modpack.bus import keys
    from modpack.datasets.samples import episode_samples, observation_spec, spans_no_jump

    cfg = compose(CFG)
    path = tmp_path / "cloth"
    write_dataset(path, cfg, episodes=2, seconds=4.0)
    first, second = Dataset(path).episodes()
    spec = observation_spec(cfg)
    clean = episode_samples(first, spec)
    assert clean.jumps == 0 and len(clean.usable_indices()) == len(clean)
    pose = zarr.open_array(str(second.path / keys.BASE_STATE / "pose"), mode="r+")
    t = zarr.open_array(str(second.path / keys.BASE_STATE / "t"), mode="r")[:]
    at = int(np.searchsorted(t, t[0] + 2.0))  # 2 s in, the odometry moves 3 m
    moved = pose[:]
    moved[at:, 0] += 3.0
    pose[:] = moved
    jumped = episode_samples(Dataset(path).episode(second.name), spec)
    assert jumped.jumps == 1
    window = (spec.n_obs_steps - 1 + spec.horizon - 1) / spec.rate_hz
    left_out = jumped.anchors[~jumped.usable]
    assert len(left_out) and 0 < len(jumped.usable_indices()) < len(jumped)
    span = float(left_out.max() - left_out.min())
    assert span <= window + 1e-6, f"{span:.2f} s of anchors left out, the window is {window:.2f} s"
    anchors, jump = np.array([0.0, 1.0, 2.0]), np.array([1.0])  # a state at 1.0 s jumped from the one before
    assert spans_no_jump(anchors, 2, 1, 1.0, jump).tolist() == [True, False, True]  # anchor 1 observes 0 and 1
    assert spans_no_jump(anchors, 1, 2, 1.0, jump).tolist() == [False, True, True]  # anchor 0's chunk reaches 1
    assert spans_no_jump(anchors, 1, 1, 1.0, jump).all()  # one row each side: nothing spans it
    data = TrainingData(path, cfg)
    assert sum(len(s.usable_indices()) for s in data.split.train + data.split.val) == len(clean) + len(jumped.usable_indices())
