"""`modpack deploy`: a trained policy drives the robot through the bridge.

Two processes on the operator's side of the bus, beside the bridge and the recorder:
`policy_process.PolicyProcess` (the only one that imports torch) builds each observation from
the bus with the training code (`datasets.samples.observe`, `policy.images`), predicts a chunk
of actions and turns it into robot commands (`commands.py`); `player.ChunkPlayer` (no torch)
plays the chunk at the command rate on `cmd/*`, ramps in safely at the start of an episode,
blends one chunk into the next, and holds when a chunk runs out or anything looks wrong. The
player asks for each chunk before the playing one runs out (`deploy/player`), so inference
never sits inside the command stream.
"""
