"""A disk that fills up, or runs below record.min_free_gb, closes the episode cleanly: it is
committed with what fitted, the operator is told, no traceback, and no new episode starts.
A real small filesystem (tmpfs, mounted by the test as root) gives the real ENOSPC."""

from __future__ import annotations

import os
import subprocess

import pytest

from modpack.cli.stages.record import RecorderLink
from modpack.config import compose
from modpack.datasets.check import check_episode
from modpack.datasets.reader import Dataset
from modpack.recording import synthetic
from modpack.recording.console import KeyReader
from modpack.recording.plan import recorder_specs
from modpack.runtime.supervisor import ProcessSpec, Supervisor

pytestmark = pytest.mark.slow

SOURCE = {"cameras": 2, "depth": 1, "joints": 2, "wrenches": 1, "width": 320, "height": 240}


@pytest.fixture
def small_disk(tmp_path):
    """A tmpfs of `size` MB at tmp_path/disk, unmounted afterwards."""
    if os.geteuid() != 0:
        pytest.skip("mounting a small tmpfs needs root (CI runs as root)")
    mounted = []

    def make(size_mb: int):
        path = tmp_path / "disk"
        path.mkdir()
        proc = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_mb}m", "tmpfs", str(path)], capture_output=True)
        if proc.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here: {proc.stderr.decode().strip()}")
        mounted.append(path)
        return path

    yield make
    for path in mounted:
        subprocess.run(["umount", "-l", str(path)], check=False)


def _record(root, *overrides):
    cfg = compose(["robot=arx5", "task=cloth", f"record.root={root}", "record.flush_interval=0.5",
                   "record.settle_time=0.2", "episodes=3", "duration=20", "bus.listen=[tcp/127.0.0.1:0]", *overrides])
    specs = [ProcessSpec("source", "modpack.recording.synthetic:SyntheticStreams", SOURCE)]
    specs += recorder_specs(cfg, synthetic.streams(SOURCE))
    with KeyReader() as keys:
        link = RecorderLink(keys)
        report = Supervisor(cfg, specs, on_tick=link.tick).run(duration=120)
    return report, link.report


def test_a_full_disk_closes_and_commits_the_episode(small_disk):
    disk = small_disk(12)
    report, status = _record(disk, "record.min_free_gb=0", "record.fsync=false")
    assert report.ok, [(f.process, f.reason) for f in report.failures]  # no process died: it was handled
    assert report.stopped_by == "write error"  # the recorder stopped by itself, and says why
    done = status["done"]
    assert len(done) == 1 and done[0]["committed"] and done[0]["stopped_by"] == "write error"
    assert "No space left on device" in status["message"] and "no new episode starts" in status["message"]
    ep = Dataset(disk / "cloth").episode("1")
    assert ep.committed and ep.attrs["write_errors"] and 0 < ep.duration_s < 20
    assert check_episode(ep).ok  # what fitted reads back whole
    assert all(ep.rows(s) > 0 for s in ep.streams)


def test_below_the_disk_floor_the_episode_is_closed_and_no_new_one_starts(small_disk):
    disk = small_disk(40)
    report, status = _record(disk, "record.min_free_gb=0.03")  # 30 MB of the 40 MB tmpfs
    assert report.ok, [(f.process, f.reason) for f in report.failures]
    done = status["done"]
    assert report.stopped_by == "disk space low"
    assert len(done) == 1 and done[0]["committed"] and done[0]["stopped_by"] == "disk space low"
    assert not done[0]["errors"]
    assert "disk low" in status["message"]
    ep = Dataset(disk / "cloth").episode("1")
    assert ep.committed and check_episode(ep).ok and 0 < ep.duration_s < 20
