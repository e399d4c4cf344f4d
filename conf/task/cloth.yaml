# Cloth placement with active perception (paper section 4.1).
defaults:
  - /schema/task@_here_
  - _self_

name: cloth
description: "Pick a cloth and place it in the basket, looking for both with the head camera"
cameras: [head, left_wrist, right_wrist]
use_torque: false
obs_rate_hz: 10.0
max_episode_s: 120.0
execute: 8          # actions of each chunk deploy executes (paper: 8)
