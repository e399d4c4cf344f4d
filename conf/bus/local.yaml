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
tls:               # mutual TLS between machines once all three are set (`modpack bus certs`); endpoints tls/host:port
  ca: null
  cert: null
  key: null
commanders: []     # certificate names allowed to publish cmd/* to this machine (needs tls); empty: anyone
ready_timeout: 60.0   # s a process may take to set up once its turn comes (a loaded PC is slow to start); (0, 600]
