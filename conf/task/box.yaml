# Box transfer with haptic feedback (paper section 4.2).
defaults:
  - /schema/task@_here_
  - _self_

name: box
description: "Lift a box with both arms and place it on a high or low shelf"
cameras: [head_left, head_right, left_wrist, right_wrist]
use_torque: true
obs_rate_hz: 10.0
max_episode_s: 120.0
execute: 16         # actions of each chunk deploy executes (paper: 16)
