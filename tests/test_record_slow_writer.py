"""A writer that a loaded host slows down is waited for, not given up on.

On two busy cores one stream's flush took 8 s (a CI run: the state writer's flushes lagged
the episode by 40 s). The rows it had written did not change meanwhile, so the main recorder
took the writer for silent after `record.close_timeout` and left the episode uncommitted.
Each zarr write that finishes (an array's block, a resize) is progress the recorder sees."""

from __future__ import annotations

import json
import time

import numpy as np
import zarr

from modpack.bus.messages import JointState
from modpack.config import compose
from modpack.recording import layout
from modpack.recording.messages import WriterStatus
from modpack.recording.recorder import Recorder
from modpack.recording.stream_writer import StreamWriter


def _recorder(tmp_path) -> Recorder:
    cfg = compose(["robot=arx5", "task=cloth", f"record.root={tmp_path}"])
    return Recorder(cfg, bus=None, name="recorder", options={"writers": ["writer-state"], "streams": ["leader/left_arm"]})


def _report(writes: int, written: int) -> WriterStatus:
    report = {"writer": "writer-state", "episode": "episode_000001", "state": "closing", "error": None,
              "closed": [], "writes": writes, "streams": {"leader/left_arm": {"written": written}}}
    return WriterStatus(report=json.dumps(report))


def test_a_finished_zarr_write_is_progress_while_the_rows_stay_the_same(tmp_path):
    rec = _recorder(tmp_path)
    rec._on_writer(_report(writes=40, written=235))
    first = rec.writer_heard["writer-state"]
    rec._on_writer(_report(writes=40, written=235))  # the same report again: no progress
    assert rec.writer_heard["writer-state"] == first
    rec._on_writer(_report(writes=41, written=235))  # one more array of the same flush written
    assert rec.writer_heard["writer-state"] > first


def test_a_closing_writer_that_keeps_writing_is_not_silent(tmp_path):
    rec = _recorder(tmp_path)
    rec.episode = "episode_000001"
    rec._close_deadline, rec.until = 0.0, time.monotonic()
    rec._on_writer(_report(writes=1, written=0))
    heard = rec.writer_heard["writer-state"]
    timeout = float(rec.rcfg.close_timeout)
    # 1.5 close timeouts after the last row count changed, but a write finished just now
    rec.writer_heard["writer-state"] = heard - 1.5 * timeout
    assert rec._writers_silent(heard)
    rec._on_writer(_report(writes=2, written=0))
    assert not rec._writers_silent(time.monotonic())


def test_a_stream_writer_reports_each_array_it_wrote(tmp_path):
    cfg = compose(["robot=arx5", "task=cloth"])
    ds = layout.dataset_dir(tmp_path, "cloth")
    layout.open_dataset(ds, "cloth")
    ep = layout.create_episode(ds, "episode_000001", {})
    writes = []
    w = StreamWriter(ep, "leader/left_arm", cfg.record, fsync=False, on_write=lambda: writes.append(1))
    for seq in range(1, 41):
        w.add(JointState(position=np.zeros(6), velocity=np.zeros(6), effort=np.zeros(6), gripper=np.zeros(1), seq=seq),
              float(seq) * 0.01)
    assert w.flush() == 40
    arrays = len(w.arrays)  # t, seq, recv and one per field
    assert arrays >= 7
    assert len(writes) >= arrays  # each array's block (and each resize) told as it finished


def test_a_backlog_is_written_a_shard_at_a_time(tmp_path):
    """A writer that fell behind (the CI host: tens of seconds of a 500 Hz stream) wrote its
    backlog as one block per array: stacking and encoding it took longer than
    record.close_timeout without a write finishing, and the recorder gave up on a writer
    that was still writing ('writer-state did not close it', a successful episode uncommitted)."""
    cfg = compose(["robot=arx5", "task=cloth"])
    ds = layout.dataset_dir(tmp_path, "cloth")
    layout.open_dataset(ds, "cloth")
    ep = layout.create_episode(ds, "episode_000001", {})
    rows_at_write = []
    w = StreamWriter(ep, "leader/left_arm", cfg.record, fsync=False, on_write=lambda: rows_at_write.append(w.health.rows))

    def add(first: int, n: int) -> None:
        for seq in range(first, first + n):
            w.add(JointState(position=np.full(6, float(seq)), velocity=np.zeros(6), effort=np.zeros(6),
                             gripper=np.zeros(1), seq=seq), float(seq) * 0.01)

    add(1, 40)
    w.flush()
    piece = w.piece_rows
    assert piece < 1000
    rows_at_write.clear()
    add(41, 10 * piece)  # ten flush intervals behind
    assert w.flush() == 10 * piece
    assert len(set(rows_at_write)) >= 10, sorted(set(rows_at_write))  # the rows grew piece by piece
    w.finish()
    positions = zarr.open_group(str(ep), mode="r")["leader/left_arm"]["position"][:]
    assert positions.shape[0] == 40 + 10 * piece
    np.testing.assert_array_equal(positions[:, 0], np.arange(1, 41 + 10 * piece, dtype=float))
