"""One stream's writer: rows buffered in memory, written in blocks, and its health.

A 500 Hz stream never appends row by row (one zarr append costs milliseconds): rows wait in
memory until `flush()`, which the writer process calls at most every `record.flush_interval`.
A flush grows every array of the stream, writes the block, then sets the group's `rows`, so a
crash at any point leaves `rows` naming only rows that every array holds.
"""

from __future__ import annotations

import asyncio
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional

import numpy as np
from zarr.core.sync import sync

from modpack.bus.codec import Message
from modpack.recording import layout, write_pipeline
from modpack.recording.columns import Column, capture_time, columns_for, stack


async def _set_rows(arrays, n0: int, n1: int, blocks) -> None:
    await asyncio.gather(*(a.setitem(slice(n0, n1), values) for a, values in zip(arrays, blocks)))


class StreamWriteError(RuntimeError):
    """Writing a stream failed (disk full, permissions): str() is one line for the user."""


def _describe(err: Exception) -> str:
    """One line for a failed write: the operating system's words where it failed there
    (zarr-python raises OSError; zarrs and obstore name the errno in their own errors)."""
    if not isinstance(err, OSError) or err.strerror is None:  # obstore's OSErrors carry only their text
        err = write_pipeline.os_error(err) or err
    if isinstance(err, OSError) and err.strerror:
        return f"{err.strerror} ({type(err).__name__})"
    lines = str(err).strip().splitlines()  # obstore appends a debug dump on further lines
    return f"{type(err).__name__}: {lines[0] if lines else ''}"


@dataclass
class StreamHealth:
    """What the episode keeps about a stream's timing; also what the live view shows."""

    rows: int = 0
    first_t: Optional[float] = None  # s, sender clock
    last_t: Optional[float] = None
    first_recv: Optional[float] = None  # s, recorder clock
    last_recv: Optional[float] = None
    gaps: int = 0  # sequence numbers skipped on the bus (messages the recorder never saw)
    gap_events: int = 0  # how many times a gap occurred
    stalls: int = 0  # times the stream went silent longer than record.stall_timeout
    longest_silence: float = 0.0  # s between two arrivals
    shape_changes: int = 0  # rows whose field shape no longer matched the stream's columns
    ages: list = field(default_factory=list)  # recv - t of a sample of rows (s)

    def rate_hz(self) -> Optional[float]:
        if self.rows < 2 or self.first_recv is None or self.last_recv == self.first_recv:
            return None
        return (self.rows - 1) / (self.last_recv - self.first_recv)

    def summary(self) -> dict:
        ages = np.asarray(self.ages) * 1e3 if self.ages else None
        rate = self.rate_hz()
        return {
            "rows": self.rows,
            "rate_hz": None if rate is None else round(rate, 3),
            "duration_s": None if self.first_recv is None else round(self.last_recv - self.first_recv, 4),
            "gaps": self.gaps, "gap_events": self.gap_events,
            "stalls": self.stalls, "longest_silence_s": round(self.longest_silence, 4),
            "shape_changes": self.shape_changes,
            "age_p50_ms": None if ages is None else round(float(np.percentile(ages, 50)), 3),
            "age_p99_ms": None if ages is None else round(float(np.percentile(ages, 99)), 3),
        }


class StreamWriter:
    AGE_SAMPLES = 4096

    def __init__(self, episode: Path, stream: str, settings, fsync: bool = True,
                 on_write: Optional[Callable[[], None]] = None):
        self.episode = episode
        # called after each zarr array write that finished (a block, a resize):
        # the writer process reports these as progress, so a flush that a loaded host makes
        # take seconds is seen to be getting on, one array at a time (recorder._writers_silent)
        self._on_write = on_write or (lambda: None)
        self.stream = stream
        self.settings = settings  # the `record` config (codec, flush interval, shard length, stall timeout)
        self.fsync = fsync
        self.pending: list[tuple[Message, float]] = []
        self.columns: Optional[list[Column]] = None
        self.group = None
        self.arrays: dict = {}
        self.health = StreamHealth()
        self._last_seq: Optional[int] = None
        self._opened = time.monotonic()
        self.error: Optional[str] = None
        self.flush_seconds = 0.0  # s of CPU-side wall time spent in flush (capacity figure)
        self.flushes = 0  # flushes that wrote rows
        self.longest_flush = 0.0  # s, the longest of them: a killed writer can lose this much beyond the interval
        self.skipped_shards_written = 0  # shards of only the fill value zarrs wrote no file for, written by zarr-python
        self.piece_rows = 1  # rows written at a time, set with the arrays (_create)

    # -- rows in
    def add(self, msg: Message, recv: float) -> None:
        h = self.health
        if self._last_seq is not None and msg.seq > self._last_seq + 1:
            h.gaps += msg.seq - self._last_seq - 1
            h.gap_events += 1
        self._last_seq = msg.seq
        if h.last_recv is not None:
            silence = recv - h.last_recv
            h.longest_silence = max(h.longest_silence, silence)
            if silence > float(self.settings.stall_timeout):
                h.stalls += 1
        if h.first_recv is None:
            h.first_recv, h.first_t = recv, capture_time(msg)
        h.last_recv, h.last_t = recv, capture_time(msg)
        if len(h.ages) < self.AGE_SAMPLES or (h.rows + len(self.pending)) % 16 == 0:
            if len(h.ages) >= self.AGE_SAMPLES:
                h.ages.pop(0)
            h.ages.append(recv - capture_time(msg))
        self.pending.append((msg, recv))

    def stalled(self, now: float) -> bool:
        """Silent longer than the stall timeout (or never heard from, once that long open)."""
        last = self.health.last_recv if self.health.last_recv is not None else self._opened
        return now - last > float(self.settings.stall_timeout)

    # -- rows out
    def _create(self, first: Message, rows: int) -> None:
        columns = columns_for(first)
        elapsed = max(time.monotonic() - self._opened, float(self.settings.flush_interval))
        rate = max(1.0, rows / elapsed)  # rows/s, from the first flush's block
        chunk_rows = int(min(8192, max(16, 2 ** math.ceil(math.log2(max(1.0, rate * float(self.settings.flush_interval)))))))
        images = any(c.kind in ("image", "depth") for c in columns)
        # A flush rewrites the shard it ends in. Frames are large, so an image shard holds one
        # flush interval of frames (each flush writes about one new shard and finishes the
        # last); small rows share a shard over record.shard_seconds.
        shard_rows = max(1, int(round(rate * float(self.settings.flush_interval)))) if images else \
            max(chunk_rows, int(rate * float(self.settings.shard_seconds)))
        self.group = layout.create_stream(
            self.episode, self.stream, type(first).__name__, columns, chunk_rows, shard_rows,
            self.settings.image_codec, self.settings.image_quality,
        )
        self.columns = columns
        # Rows through zarrs' Rust pipeline, RGB frames through zarr-python's (write_pipeline.py).
        # Every row is data: without write_empty_chunks zarr compares each chunk with the fill
        # value before writing it, which doubled the cost of a camera's block (43 against 21 ms
        # for 30 frames here); the setting lives in the Array object, not in the stored
        # metadata, so the arrays opened to write need it again.
        self.arrays = write_pipeline.open_for_writing(
            layout.stream_path(self.episode, self.stream), {c.name: c.kind for c in columns},
            str(self.settings.write_pipeline))
        # a backlog is written at most a shard's rows at a time (see flush)
        self.piece_rows = max(layout.shard_rows(a) for a in self.arrays.values())

    def flush(self) -> int:
        """Write the buffered rows; returns how many. Raises StreamWriteError on a write error.
        A backlog (a loaded host's writer falls behind) is written a shard's worth of rows at a time, each piece
        whole (rows, metadata, fsync) before the next: every zarr write stays about as short as
        a normal flush's, so progress shows at the same pace however long the backlog, and a
        writer killed mid-backlog keeps every piece before."""
        if not self.pending or self.error is not None:
            return 0
        started = time.perf_counter()
        rows, self.pending = self.pending, []
        try:
            if self.group is None:
                self._create(rows[0][0], len(rows))
            # One write a flush: a block that crosses a shard boundary costs zarr no more than
            # an aligned one (it rewrites the shard it ends in either way), while each extra
            # write costs a metadata update and a filesystem sync.
            for i in range(0, len(rows), self.piece_rows):
                self._write(rows[i:i + self.piece_rows])
        except (KeyboardInterrupt, SystemExit):
            raise
        except BaseException as err:  # disk full, permissions, a row zarr cannot take, a panic in zarrs' Rust
            # (pyo3's PanicException is a BaseException): the stream stops, the episode closes and says why
            self.error = f"{self.stream}: {_describe(err)}"
            raise StreamWriteError(self.error) from None
        finally:
            took = time.perf_counter() - started
            self.flush_seconds += took
            self.flushes += 1
            self.longest_flush = max(self.longest_flush, took)
        return len(rows)

    def _write(self, rows: list[tuple[Message, float]]) -> None:
        block, mismatched = stack(self.columns, rows)
        n0, n1 = self.health.rows, self.health.rows + len(rows)
        self._reserve_rows(n1)
        # every column's block in one pass of zarr's event loop, not one round trip an array
        # (a loaded host makes each handover between the threads wait for a time slice)
        sync(_set_rows([self.arrays[name].async_array for name in block], n0, n1, list(block.values())))
        self.skipped_shards_written += write_pipeline.write_skipped_shards(
            layout.stream_path(self.episode, self.stream), self.arrays, n0, n1)
        self._on_write()
        if self.fsync:  # the rows are on disk before `rows` names them (a power cut in between keeps the old `rows`)
            layout.sync_filesystem(self.episode)
        self.health.rows = n1
        self.health.shape_changes += mismatched
        self.group.attrs.update({"rows": n1})
        if self.fsync:  # and `rows` itself, before the next flush
            layout.sync_filesystem(self.episode)

    def _reserve_rows(self, n: int) -> None:
        """Grow the arrays ahead of the rows, not at every flush: a resize rewrites each
        array's metadata (a few ms apiece). The capacity at least doubles, so an episode of
        any length resizes a few times, not once a shard; capacity that holds no rows costs
        nothing on disk (no chunk is written for it). Rows past `rows` are not data; finish()
        and the recovery trim them."""
        arr = next(iter(self.arrays.values()))
        if arr.shape[0] >= n:
            return
        step = layout.shard_rows(arr)
        capacity = (max(n, 2 * arr.shape[0]) // step + 1) * step
        for a in self.arrays.values():
            a.resize((capacity, *a.shape[1:]))
            self._on_write()

    def finish(self) -> dict:
        """Final flush; the stream's health goes into its group's attributes."""
        try:
            self.flush()
        finally:
            summary = self.health.summary()
            summary["flush_s"] = round(self.flush_seconds, 4)  # wall time spent writing this stream
            summary["flushes"] = self.flushes
            summary["flush_max_s"] = round(self.longest_flush, 4)
            if self.error:
                summary["error"] = self.error
        if self.group is not None:
            try:
                for a in self.arrays.values():  # the capacity ahead goes: arrays hold exactly the rows
                    if a.shape[0] != self.health.rows:
                        a.resize((self.health.rows, *a.shape[1:]))
                        self._on_write()
                self.group.attrs.update({"rows": self.health.rows, "health": summary})
            except (KeyboardInterrupt, SystemExit):
                raise
            except BaseException as err:  # as in flush()
                raise StreamWriteError(f"{self.stream}: {_describe(err)}") from None
        return summary
