# 7-DoF GELLO-style leader arms for the RB-Y1m arms (generated: `modpack leader generate robot=rby1m`).
defaults:
  - /schema/leader_arm@_here_
  - _self_

name: rby1m_7dof
path: leader_arms://rby1m_7dof
follower: rby1m
dof: 7
arms: [left_arm, right_arm]
ports: {left_arm: null, right_arm: null}  # serial port per arm (e.g. leader_arm.ports.left_arm=/dev/ttyUSB0); no default
baudrate: 4000000
backend: auto  # real servos with operator=hardware, the emulator with operator=scripted
# How the arm is generated; after changing anything here run `modpack leader generate robot=rby1m`
# (the files in leader_arms/rby1m_7dof/ are its output, and a test checks they are current).
generator:
  source_group: right_arm
  scale: 1.0
  safety_margin: 1.5
  passive_joints: [5, 7]     # paper: joint 5 for stable control, joint 7 for wrist mobility
  haptic_torque: [0.3, 0.3, 0.3, 0.3, 0.0, 0.2, 0.0]   # N m of force-feedback headroom per joint
