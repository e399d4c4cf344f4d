# The paper's cloth task (section 4.1) on the simulated ARX5 mobile robot, end to end:
# record demonstrations, train the three policy variants, evaluate each in 25 seeded rollouts.
#   modpack run recipes/cloth_sim.yaml             # resumable: a finished step is skipped
#   modpack run recipes/cloth_sim.yaml --dry-run   # what would run
# Results: $XDG_DATA_HOME/modpack/recipes/cloth_sim/ (results.md, success.png).
#
# Until the expert operator is built (issue 13), the demonstrations are the scripted operator's
# sweeps, which do not solve the task: the task's success check labels them failures, so train
# keeps both outcomes, and the policies learn the sweep, not the task.
name: cloth_sim
description: Cloth placement on the simulated ARX5 (MuJoCo), the paper's Head Cam, Wrist Cam and All Cam policies

# every stage's: the robot, its physics follower, the task, and camera frames of 320x240
# (640x480 is more than two cores draw beside everything else at 30 Hz)
overrides:
  - robot=arx5
  - robot.bridge.backend=mujoco
  - task=cloth
  - robot.cameras.head.width=320
  - robot.cameras.head.height=240
  - robot.cameras.left_wrist.width=320
  - robot.cameras.left_wrist.height=240
  - robot.cameras.right_wrist.width=320
  - robot.cameras.right_wrist.height=240

# the paper's policy variants for cloth: which cameras the policy sees
variants:
  head_cam:
    - task.cameras=[head]
  wrist_cam:
    - task.cameras=[left_wrist,right_wrist]
  all_cam:
    - task.cameras=[head,left_wrist,right_wrist]

stages:
  - kind: record
    episodes: 20
    # the scripted headset drives the head (the arx5's action holds the head pose the head
    # module sends, head/target); the scripted operator drives the arms and the base. With the
    # emulated leader arms and phone too (modules=[arms,base,head], as make demo runs) beside
    # MuJoCo's cameras, two cores were not enough: the arms' emulator missed its replies.
    overrides:
      - modules=[head]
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
