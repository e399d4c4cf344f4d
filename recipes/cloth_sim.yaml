# The paper's cloth task (section 4.1) on the simulated ARX5 mobile robot, end to end:
# record the expert's demonstrations through the whole stack, train the three policy
# variants, evaluate each in 25 seeded rollouts.
#   modpack run recipes/cloth_sim.yaml --variant head_cam   # record, train and evaluate Head Cam only
#   modpack run recipes/cloth_sim.yaml             # every variant; resumable: a finished step is skipped
#   modpack run recipes/cloth_sim.yaml --dry-run   # what would run
# Results: $XDG_DATA_HOME/modpack/recipes/cloth_sim/ (results.md, success.png).
#
# The demonstrations are the expert operator's (operator=scripted with task=cloth and all three
# device modules): it moves the emulated leader arms, the scripted phone and the scripted
# headset, so every command passes the arms, base and head modules, the bus and the bridge.
# Each episode is labelled by the task's success check, and train keeps the successes.
name: cloth_sim
description: Cloth placement on the simulated ARX5 (MuJoCo), the paper's Head Cam, Wrist Cam and All Cam policies

# every stage's: the robot, its physics follower, the task, and camera frames of 160x120 (the
# expert's whole stack beside MuJoCo's three cameras at 320x240 is more than two cores carry;
# the CPU policy sees 96 px images)
overrides:
  - robot=arx5
  - robot.bridge.backend=mujoco
  - task=cloth
  - robot.cameras.head.width=160
  - robot.cameras.head.height=120
  - robot.cameras.left_wrist.width=160
  - robot.cameras.left_wrist.height=120
  - robot.cameras.right_wrist.width=160
  - robot.cameras.right_wrist.height=120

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
    # the expert through the leader arms, the phone and the headset; an episode ends on the
    # task's success check (record.stop_on_success), after 56 to 63 s here
    overrides:
      - modules=[arms,base,head]
      - operator=scripted
      - duration=100
      - task.max_episode_s=100
      # the emulated servo bus beside MuJoCo's rendering on two cores: more retries of a late
      # reply (the real-hardware default, 3, stays for real arms)
      - modules.arms.comm_retries=20
  - kind: train    # a CPU's model (96 px images, ViT-Ti's first 6 blocks, a 3-block DiT), 500 steps of 32
    overrides:
      - policy.outcomes=[success]
      - policy.use_depth=false
      - policy.val_fraction=0.05
      - policy.batch_size=32
      - policy.max_steps=500
      - policy.warmup_steps=50
      - policy.lr=0.0003
  - kind: deploy
    episodes: 25
    overrides:
      - duration=60    # s, a rollout's longest (it ends earlier on the task's success check)
