"""Read a recorded dataset: its episodes, their metadata and their streams."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Optional

import numpy as np

from modpack.recording import image_codecs  # noqa: F401  (registers the image codecs with zarr)
from modpack.recording import layout


class DatasetError(RuntimeError):
    """A dataset or episode that cannot be read (one line for the user)."""


@dataclass
class Episode:
    path: Path

    @property
    def name(self) -> str:
        return self.path.name

    @property
    def committed(self) -> bool:
        return layout.is_committed(self.path)

    @cached_property
    def attrs(self) -> dict:
        try:
            return layout.episode_attrs(self.path)
        except layout.LayoutError as err:
            raise DatasetError(str(err)) from None

    @cached_property
    def commit(self) -> dict:
        return layout.read_commit(self.path) if self.committed else {}

    @property
    def outcome(self) -> Optional[str]:
        return self.attrs.get("outcome")

    @property
    def recovered(self) -> bool:
        return bool(self.commit.get("recovered"))

    @property
    def duration_s(self) -> Optional[float]:
        return self.attrs.get("duration_s")

    @cached_property
    def groups(self) -> dict:
        try:
            return layout.stream_groups(self.path)
        except Exception as err:  # zarr raises several kinds for a damaged hierarchy
            raise DatasetError(f"{self.name}: cannot read its streams ({type(err).__name__}: {err})") from None

    @property
    def streams(self) -> list[str]:
        return list(self.groups)

    def rows(self, stream: str) -> int:
        return layout.stream_rows(self.groups[stream])

    def health(self, stream: str) -> dict:
        return dict(self.groups[stream].attrs.get("health", {}))

    def columns(self, stream: str) -> dict[str, str]:
        return dict(self.groups[stream].attrs.get("columns", {}))

    def read(self, stream: str, columns: Optional[list[str]] = None) -> dict[str, np.ndarray]:
        if stream not in self.groups:
            raise DatasetError(f"{self.name} has no stream '{stream}' (it has: {', '.join(self.streams)})")
        return layout.read_stream(self.groups[stream], columns)

    def array(self, stream: str, column: str):
        """The zarr array of one column (for reading frames a few at a time)."""
        return layout.stream_arrays(self.groups[stream])[column]

    def rate_hz(self, stream: str) -> Optional[float]:
        n = self.rows(stream)
        if n < 2:
            return None
        recv = self.array(stream, "recv")
        span = float(recv[n - 1]) - float(recv[0])
        return (n - 1) / span if span > 0 else None

    def size_bytes(self) -> int:
        return layout.disk_bytes(self.path)


class Dataset:
    def __init__(self, path: Path):
        self.path = Path(path).expanduser()
        if not self.path.is_dir():
            raise DatasetError(f"no dataset at {self.path}")
        if not layout.is_dataset(self.path):
            raise DatasetError(f"{self.path} is not a modpack dataset (no zarr.json with modpack_dataset)")

    def episodes(self, committed_only: bool = False) -> list[Episode]:
        eps = [Episode(self.path / n) for n in layout.episode_names(self.path)]
        return [e for e in eps if e.committed] if committed_only else eps

    def episode(self, name: str) -> Episode:
        if name.isdigit():
            name = f"episode_{int(name):06d}"
        path = self.path / name
        if not layout.EPISODE_RE.match(name) or not path.is_dir():
            have = ", ".join(layout.episode_names(self.path)) or "none"
            raise DatasetError(f"{self.path.name} has no episode '{name}' (episodes: {have})")
        return Episode(path)


def resolve_dataset(where: str | None, root: str | None, task: str | None) -> Path:
    """A dataset given as a path, or by task name under the record root."""
    if where:
        p = Path(where).expanduser()
        if p.is_dir() or "/" in where or where.startswith("."):
            return p
        return layout.dataset_dir(root, where)
    if task:
        return layout.dataset_dir(root, task)
    raise DatasetError("name a dataset: a folder, or a task (e.g. cloth)")
