# Vision Pro head pose -> neck target, decoupled from base motion (paper 3.2.3); the head
# camera streamed back to the headset over avp-stream's WebRTC video path.
defaults:
  - /schema/modules/head@head
  - _self_

head:
  rate_hz: 60.0
  timeout: 0.1
  reengage_after: 0.5
  max_head_speed: 2.0
  max_head_turn_rate: 15.0
  headset_ip: null  # the Vision Pro's address (the Tracking Streamer app shows it); needed with operator=hardware
  basis: [[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
  solver: null
  ik_damping: 0.001
  ik_max_iterations: 30
  ik_rotation_weight: 1.0
  reach_tolerance: 0.001
  reach_tolerance_deg: 0.5
  reconnect_interval: 0.5
  stream_video: true
  video_cameras: null
  video_port: 9999
  scripted_rate_hz: 90.0
  scripted_recording: null
  scripted_receive_video: true
