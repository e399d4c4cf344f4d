"""The frame cache: each file holds exactly the frames its samples name (another observation
rate or other inputs make another file, never a stale one), and a cached frame is the
recorded frame, squared."""

from __future__ import annotations

import numpy as np
import pytest

from modpack.config import compose
from modpack.datasets.reader import Dataset
from modpack.datasets.samples import episode_samples, observation_spec
from modpack.datasets.synthetic_episodes import write_dataset
from modpack.policy import images
from modpack.policy.errors import PolicyError
from modpack.policy.frames import FrameCache


@pytest.fixture(scope="module")
def episode(tmp_path_factory):
    cfg = compose(["robot=arx5", "task=cloth", "task.cameras=[head]"])
    path = write_dataset(tmp_path_factory.mktemp("ds") / "cloth", cfg, episodes=1, seconds=2.5)
    return path, Dataset(path).episodes()[0]


@pytest.mark.parametrize("rate", [10.0, 5.0])
def test_a_cached_frame_is_the_recorded_frame_at_any_rate(episode, rate, tmp_path):
    path, ep = episode
    cfg = compose(["robot=arx5", "task=cloth", "task.cameras=[head]", f"task.obs_rate_hz={rate}"])
    spec = observation_spec(cfg)
    s = episode_samples(ep, spec)
    root = tmp_path.parent / "shared-cache"  # the same cache folder for both rates
    cache = FrameCache(path, [s], spec.images, 32, 4.0, root=root)
    for image in spec.images:
        for k in (0, len(s) // 2, len(s) - 1):
            frame = int(s.frames[image.name][k])
            want = images.square(ep.array(image.stream, image.column)[frame], image.kind, cache.side, 4.0)
            assert np.array_equal(cache.get(0, image.name, frame), want)


def test_other_anchors_make_another_file_and_a_foreign_frame_is_refused(episode, tmp_path):
    path, ep = episode
    files = []
    for rate in (10.0, 5.0):
        cfg = compose(["robot=arx5", "task=cloth", "task.cameras=[head]", f"task.obs_rate_hz={rate}"])
        spec = observation_spec(cfg)
        cache = FrameCache(path, [episode_samples(ep, spec)], spec.images, 32, 4.0, root=tmp_path)
        files.append(set(cache.files.values()))
    assert not files[0] & files[1]
    held = cache.frames[(0, "head")]
    missing = int(next(k for k in range(held.max()) if k not in set(held)))
    with pytest.raises(PolicyError, match="does not hold frame"):
        cache.get(0, "head", missing)
