# The cloth workflow in about ten minutes on a 2-core machine: a first run end to end on the
# simulated ARX5 (MuJoCo), one policy variant (Head Cam), small everything. cloth_sim is the
# paper's full size.
#   modpack run cloth_sim_quick
# Results: $XDG_DATA_HOME/modpack/recipes/cloth_sim_quick/ (results.md, success.png).
#
# Until the expert operator is built (issue 13), the demonstrations are the scripted operator's
# sweeps, which do not solve the task: the policy learns the sweep, and its success is 0 %.
name: cloth_sim_quick
description: Cloth placement on the simulated ARX5, the Head Cam policy, small and quick

# every stage's: the robot, its physics follower, the task, and small camera frames at 15 Hz
overrides:
  - robot=arx5
  - robot.bridge.backend=mujoco
  - task=cloth
  - robot.cameras.head.width=160
  - robot.cameras.head.height=120
  - robot.cameras.head.rate_hz=15
  - robot.cameras.left_wrist.width=160
  - robot.cameras.left_wrist.height=120
  - robot.cameras.left_wrist.rate_hz=15
  - robot.cameras.right_wrist.width=160
  - robot.cameras.right_wrist.height=120
  - robot.cameras.right_wrist.rate_hz=15

variants:
  head_cam:
    - task.cameras=[head]

stages:
  - kind: record
    episodes: 4
    overrides:   # the scripted headset drives the head (the arx5's action holds its head pose)
      - modules=[head]
      - operator=scripted
      - duration=10
  - kind: train    # the CPU's model (96 px images, ViT-Ti's first 6 blocks, a 3-block DiT)
    overrides:
      - policy.outcomes=[success,failure]
      - policy.use_depth=false
      - policy.batch_size=16
      - policy.max_steps=60
      - policy.warmup_steps=10
      - policy.lr=0.0003
  - kind: deploy
    episodes: 4
    overrides:
      - duration=15    # s, a rollout's longest (it ends earlier on the task's success check)
