"""`modpack data check`: every shard of every stream is on disk and decodes, and the streams agree in length."""

from __future__ import annotations

from dataclasses import dataclass, field

from modpack.datasets.reader import DatasetError, Episode
from modpack.recording import layout


@dataclass
class EpisodeCheck:
    episode: str
    problems: list[str] = field(default_factory=list)
    rows: int = 0  # rows read back
    chunks: int = 0  # shards read and decoded

    @property
    def ok(self) -> bool:
        return not self.problems


def check_episode(ep: Episode) -> EpisodeCheck:
    result = EpisodeCheck(ep.name)
    if not ep.committed:
        result.problems.append("not committed (recover or discard it)")
    try:
        groups = ep.groups
    except DatasetError as err:
        result.problems.append(str(err))
        return result
    for stream, group in groups.items():
        n = ep.rows(stream)
        for column, arr in group.arrays():
            if arr.shape[0] < n:
                result.problems.append(f"{stream}/{column}: {arr.shape[0]} rows, the stream says {n}")
                continue
            folder = layout.stream_path(ep.path, stream) / column
            for start, stop, key in layout.shard_keys(arr, 0, n):  # a lost file reads as the fill value
                if not (folder / key).is_file():
                    result.problems.append(f"{stream}/{column} rows {start}-{min(stop, n) - 1}: its shard file "
                                           f"{key} is missing (those rows would read as {arr.fill_value!r})")
            step = layout.shard_rows(arr)
            for start in range(0, n, step):
                stop = min(n, start + step)
                try:
                    arr[start:stop]
                    result.chunks += 1
                    result.rows += stop - start
                except Exception as err:  # a damaged chunk: name it and go on with the rest
                    result.problems.append(f"{stream}/{column} rows {start}-{stop - 1}: does not decode "
                                           f"({type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''})")
    return result
