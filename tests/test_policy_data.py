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
