# The paper's customized mobile robot: two 6-DoF ARX5 arms, a third ARX5 as the neck carrying
# the head camera (an iPhone, RGB-D), on a holonomic TidyBot++ base. Arm figures from the
# arx5-interface SDK's X5 config (joint_pos_min/max, joint_vel_max, gripper_width).
defaults:
  - /schema/robot@_here_
  - _self_

name: arx5
description: "Custom mobile robot: 2 x ARX5 arms + ARX5 neck on a TidyBot++ holonomic base"
default_leader_arm: arx5_6dof
head_group: neck

groups:
  left_arm:
    urdf: package://arx5_interface/models/X5.urdf
    joints: [joint1, joint2, joint3, joint4, joint5, joint6]
    ee_frame: eef_link
    mount_xyz: [0.0, 0.22, 0.80]
    mount_rpy: [0.0, 0.0, 0.0]
    lower: [-3.14, -0.05, -0.1, -1.6, -1.57, -2.0]
    upper: [2.618, 3.5, 3.2, 1.55, 1.57, 2.0]
    max_velocity: [5.0, 5.0, 5.5, 5.5, 5.0, 5.0]
    max_acceleration: [20.0, 20.0, 20.0, 20.0, 20.0, 20.0]
    home: [0.0, 0.6, 0.6, 0.0, 0.0, 0.0]
    gripper: {joint: left_gripper, lower: 0.0, upper: 0.088, max_velocity: 0.3, home: 0.044}
  right_arm:
    urdf: package://arx5_interface/models/X5.urdf
    joints: [joint1, joint2, joint3, joint4, joint5, joint6]
    ee_frame: eef_link
    mount_xyz: [0.0, -0.22, 0.80]
    mount_rpy: [0.0, 0.0, 0.0]
    lower: [-3.14, -0.05, -0.1, -1.6, -1.57, -2.0]
    upper: [2.618, 3.5, 3.2, 1.55, 1.57, 2.0]
    max_velocity: [5.0, 5.0, 5.5, 5.5, 5.0, 5.0]
    max_acceleration: [20.0, 20.0, 20.0, 20.0, 20.0, 20.0]
    home: [0.0, 0.6, 0.6, 0.0, 0.0, 0.0]
    gripper: {joint: right_gripper, lower: 0.0, upper: 0.088, max_velocity: 0.3, home: 0.044}
  neck:
    urdf: package://arx5_interface/models/X5.urdf
    joints: [joint1, joint2, joint3, joint4, joint5, joint6]
    ee_frame: eef_link
    mount_xyz: [-0.10, 0.0, 1.00]
    mount_rpy: [0.0, 0.0, 0.0]
    lower: [-3.14, -0.05, -0.1, -1.6, -1.57, -2.0]
    upper: [2.618, 3.5, 3.2, 1.55, 1.57, 2.0]
    max_velocity: [3.0, 3.0, 3.0, 3.0, 3.0, 3.0]
    max_acceleration: [10.0, 10.0, 10.0, 10.0, 10.0, 10.0]
    home: [0.0, 1.0, 1.0, 0.0, 0.0, 0.0]

base:
  max_linear_velocity: 0.5
  max_angular_velocity: 1.57
  max_linear_acceleration: 0.5
  max_angular_acceleration: 1.57
  max_target_distance: 1.0
  home: [0.0, 0.0, 0.0]

cameras:
  head: {width: 640, height: 480, rate_hz: 30.0, depth: true, mount: neck}
  left_wrist: {width: 640, height: 480, rate_hz: 30.0, depth: false, mount: left_arm}
  right_wrist: {width: 640, height: 480, rate_hz: 30.0, depth: false, mount: right_arm}

contacts: []   # no F/T sensors on the ARX5 arms, so no simulated wrench either

# Paper, appendix "Policy": 3 + 9 + 7 + 7 = 26.
action:
  - {name: base, source: base, representation: se2, dim: 3}
  - {name: head, source: head_pose, representation: xyz_rot6d, dim: 9}
  - {name: left_arm, source: left_arm, representation: joints, dim: 6}
  - {name: left_gripper, source: left_arm.gripper, representation: gripper, dim: 1}
  - {name: right_arm, source: right_arm, representation: joints, dim: 6}
  - {name: right_gripper, source: right_arm.gripper, representation: gripper, dim: 1}

bridge:
  backend: sim_kinematic
  rate_hz: 500.0
  state_rate_hz: 100.0
  max_lead: 0.1  # s at maximum velocity a setpoint may run ahead of the measured state
  remote: false
