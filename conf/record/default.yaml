# How `modpack record` keeps episodes (schema: modpack.config.schema.RecordConfig).
defaults:
  - /schema/record@_here_
  - _self_

root: null             # null: $XDG_DATA_HOME/modpack/datasets; one folder per task inside
image_codec: jpeg      # jpeg | jpegxl | png (RGB); depth is stored losslessly (zstd)
image_quality: 95      # [1, 100]
flush_interval: 1.0    # s, at most this much of a stream is lost if its writer dies; (0, 60]
min_free_gb: 2.0       # GB, an episode is closed cleanly below this much free disk; [0, 1e6]
camera_writers: 1      # writer processes for cameras; [1, 16]
shard_seconds: 10.0    # s of a low-rate stream per shard file (a camera's shard: one flush interval); [1, 600]
stall_timeout: 0.5     # s, a silent stream is marked stalled; (0, 60]
fsync: true            # flushed data reaches the disk before the next flush
write_pipeline: zarrs  # zarrs (Rust) | zarr (zarr-python): what encodes every array but RGB frames (those: always zarr-python)
unattended_outcome: success   # outcome of episodes recorded with episodes=N
settle_time: 1.0       # s, before the first unattended episode; [0, 60]
reset_settle_tolerance: 0.05  # rad (m for the base), in sim an episode opens after a reset once the follower is this close to the commands; [0.001, 1]
reset_settle_timeout: 20.0    # s the longest that wait lasts before the episode opens anyway; 0: no wait; [0, 600]
close_timeout: 10.0    # s a closing writer may go without progress (a write finished, its threads running or waiting for a CPU) before the recorder gives up on it; (0, 600]
stop_on_success: true  # in sim, an unattended episode ends once the task's success check holds success_hold s
success_hold: 2.0      # s; [0, 60]
stop_limit: 600.0      # s the longest a stop, or an episode's close, waits for writers that still write what they hold; [close_timeout, 3600]
