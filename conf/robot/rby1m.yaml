# Rainbow Robotics RB-Y1m: two 7-DoF arms with wrist F/T sensors, a 2-DoF neck (yaw, pitch),
# a 6-DoF torso, on a holonomic base. The URDF is built by modpack.robots.rby1m.urdf_model
# from public figures (sources cited there).
defaults:
  - /schema/robot@_here_
  - _self_

name: rby1m
description: "RB-Y1m: 2 x 7-DoF arms, 6-DoF torso, 2-DoF neck, holonomic base"
default_leader_arm: rby1m_7dof
head_group: neck

groups:
  torso:
    urdf: modpack://robots/rby1m/rby1m.urdf
    joints: [torso_0, torso_1, torso_2, torso_3, torso_4, torso_5]
    max_velocity: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
    max_acceleration: [4.0, 4.0, 4.0, 4.0, 4.0, 4.0]
    home: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  right_arm:
    urdf: modpack://robots/rby1m/rby1m.urdf
    joints: [right_arm_0, right_arm_1, right_arm_2, right_arm_3, right_arm_4, right_arm_5, right_arm_6]
    ee_frame: ee_right
    max_velocity: [2.0, 2.0, 2.0, 2.0, 3.0, 3.0, 3.0]
    max_acceleration: [10.0, 10.0, 10.0, 10.0, 15.0, 15.0, 15.0]
    home: [0.0, -0.2, 0.0, -1.2, 0.0, 0.6, 0.0]
    gripper: {joint: right_gripper, lower: 0.0, upper: 0.1, max_velocity: 0.1, home: 0.05}
    wrench_sensor: true
  left_arm:
    urdf: modpack://robots/rby1m/rby1m.urdf
    joints: [left_arm_0, left_arm_1, left_arm_2, left_arm_3, left_arm_4, left_arm_5, left_arm_6]
    ee_frame: ee_left
    max_velocity: [2.0, 2.0, 2.0, 2.0, 3.0, 3.0, 3.0]
    max_acceleration: [10.0, 10.0, 10.0, 10.0, 15.0, 15.0, 15.0]
    home: [0.0, 0.2, 0.0, -1.2, 0.0, 0.6, 0.0]
    gripper: {joint: left_gripper, lower: 0.0, upper: 0.1, max_velocity: 0.1, home: 0.05}
    wrench_sensor: true
  neck:
    urdf: modpack://robots/rby1m/rby1m.urdf
    joints: [head_0, head_1]
    ee_frame: head_camera
    max_velocity: [2.0, 2.0]
    max_acceleration: [10.0, 10.0]
    home: [0.0, 0.0]

base:
  max_linear_velocity: 1.0
  max_angular_velocity: 1.57
  max_linear_acceleration: 1.0
  max_angular_acceleration: 2.0
  max_target_distance: 1.0
  home: [0.0, 0.0, 0.0]

cameras:
  head_left: {width: 640, height: 480, rate_hz: 30.0, depth: false, mount: neck}
  head_right: {width: 640, height: 480, rate_hz: 30.0, depth: false, mount: neck}
  left_wrist: {width: 640, height: 480, rate_hz: 30.0, depth: false, mount: left_arm}
  right_wrist: {width: 640, height: 480, rate_hz: 30.0, depth: false, mount: right_arm}

contacts:
  - {group: left_arm, kind: spring_plane, point: [0.0, 0.0, 0.75], normal: [0.0, 0.0, 1.0], stiffness: 2000.0, damping: 20.0}
  - {group: right_arm, kind: spring_plane, point: [0.0, 0.0, 0.75], normal: [0.0, 0.0, 1.0], stiffness: 2000.0, damping: 20.0}

# Paper, appendix "Policy": 3 + 2 + 8 + 8 = 21.
action:
  - {name: base, source: base, representation: se2, dim: 3}
  - {name: neck, source: neck, representation: pitch_yaw, dim: 2}
  - {name: left_arm, source: left_arm, representation: joints, dim: 7}
  - {name: left_gripper, source: left_arm.gripper, representation: gripper, dim: 1}
  - {name: right_arm, source: right_arm, representation: joints, dim: 7}
  - {name: right_gripper, source: right_arm.gripper, representation: gripper, dim: 1}

bridge:
  backend: sim_kinematic
  rate_hz: 500.0
  state_rate_hz: 100.0
  max_lead: 0.1  # s at maximum velocity a setpoint may run ahead of the measured state
  remote: false
