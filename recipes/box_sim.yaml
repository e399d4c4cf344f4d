# The paper's box task (section 4.2) on the simulated RB-Y1m, end to end: record
# demonstrations, train the three policy variants, evaluate each in 25 seeded rollouts.
#   modpack run recipes/box_sim.yaml
# Results: $XDG_DATA_HOME/modpack/recipes/box_sim/ (results.md, success.png).
#
# Until the expert operator is built (issue 13), the demonstrations are the scripted operator's
# sweeps, which do not solve the task: the task's success check labels them failures, so train
# keeps both outcomes, and the policies learn the sweep, not the task.
name: box_sim
description: Box transfer on the simulated RB-Y1m (MuJoCo), the paper's All Cam, Head Cam and All Cam + Torque policies

overrides:
  - robot=rby1m
  - robot.bridge.backend=mujoco
  - task=box
  - robot.cameras.head_left.width=320
  - robot.cameras.head_left.height=240
  - robot.cameras.head_right.width=320
  - robot.cameras.head_right.height=240
  - robot.cameras.left_wrist.width=320
  - robot.cameras.left_wrist.height=240
  - robot.cameras.right_wrist.width=320
  - robot.cameras.right_wrist.height=240

# the paper's policy variants for box: cameras, and the arms' joint-effort history
variants:
  all_cam:
    - task.cameras=[head_left,head_right,left_wrist,right_wrist]
    - task.use_torque=false
  head_cam:
    - task.cameras=[head_left,head_right]
    - task.use_torque=false
  all_cam_torque:
    - task.cameras=[head_left,head_right,left_wrist,right_wrist]
    - task.use_torque=true

stages:
  - kind: record
    episodes: 20
    # the scripted operator drives every joint group: the rby1m's action (arm joints,
    # grippers, neck, base) needs no module's output
    overrides:
      - operator=scripted
      - duration=15
  - kind: train    # a CPU's model (96 px images, ViT-Ti's first 6 blocks, a 3-block DiT), 300 steps of 16
    overrides:
      - policy.outcomes=[success,failure]
      - policy.batch_size=16
      - policy.max_steps=300
      - policy.epochs=100
      - policy.warmup_steps=50
      - policy.lr=0.0003
  - kind: deploy
    episodes: 25
    overrides:
      - duration=30    # s, a rollout's longest (it ends earlier on the task's success check)
