"""Deploy's own bus messages: chunks from the policy process, the player's state back."""

from __future__ import annotations

import numpy as np

from modpack.bus.codec import Message, message

CHUNK_STREAM = "deploy/chunk"
PLAYER_STREAM = "deploy/player"


@message
class ActionChunk(Message):
    """A predicted chunk, already in command space (commands.CommandLayout): row k is due at
    `t_obs + k * dt` (the observation's anchor on the receiver's monotonic clock, s).

    commands: K x D float64, the first `execute` rows are played.
    episode: the recorder's episode it was computed for; request: the player's request it answers.
    inference_ms: observation to chunk, ms. stop: non-empty when the policy process stops the
    episode (a stale observation, a non-finite action): the player then holds.
    """

    episode: str
    request: int
    t_obs: float
    dt: float
    execute: int
    commands: np.ndarray
    inference_ms: float
    stop: str


@message
class PlayerState(Message):
    """The player, a few times a second and whenever it asks for a chunk.

    phase: idle | starting | ramping | playing | holding | halted.
    request: the chunk it waits for (-1: none); need_by: monotonic time (s) the playing chunk
    runs out (0: now). holds: how often a chunk ran out before the next arrived this episode.
    reason: why it halted.
    """

    episode: str
    phase: str
    request: int
    need_by: float
    holds: int
    chunks: int
    reason: str
