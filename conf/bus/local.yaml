# Everything on this machine: zenoh peers on loopback, no multicast scouting.
defaults:
  - /schema/bus@_here_
  - _self_

mode: peer
listen: [tcp/127.0.0.1:7447]
connect: []
namespace: modpack
shared_memory: true
shm_pool_mb: 64
shm_threshold: 65536
command_timeout: 0.1
ready_timeout: 60.0   # s a process may take to set up once its turn comes (a loaded PC is slow to start); (0, 600]
