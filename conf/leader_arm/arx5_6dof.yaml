# 6-DoF GELLO-style leader arms for the ARX5 arms (generated: `modpack leader generate robot=arx5`).
defaults:
  - /schema/leader_arm@_here_
  - _self_

name: arx5_6dof
path: leader_arms://arx5_6dof
follower: arx5
dof: 6
arms: [left_arm, right_arm]
ports: {left_arm: null, right_arm: null}  # serial port per arm (e.g. leader_arm.ports.left_arm=/dev/ttyUSB0); no default
baudrate: 4000000
backend: auto  # real servos with operator=hardware, the emulator with operator=scripted
# How the arm is generated; after changing anything here run `modpack leader generate robot=arx5`
# (the files in leader_arms/arx5_6dof/ are its output, and a test checks they are current).
generator:
  source_group: right_arm
  scale: 1.0
  safety_margin: 1.5
  passive_joints: [5, 6]     # paper: joints 5 and 6 unactuated for wrist mobility
  haptic_torque: []
