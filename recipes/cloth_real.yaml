# The paper's cloth task with the real devices: a person calibrates the leader arms and the
# backpack phone, records the demonstrations by teleoperation, and watches the evaluation.
# The run stops at every step that needs the person, says what to do, and how to go on:
#   modpack run recipes/cloth_real.yaml                      # stops at the first such step
#   modpack run recipes/cloth_real.yaml --confirm setup      # done: go on to the next one
#
# The serial ports and the headset's address below are examples (the README's): put yours.
# No real robot's SDK is wired into modpack yet: the follower is the robot config's bridge
# backend (robot.bridge.backend, today a simulated one) until one is.
name: cloth_real
description: Cloth placement with the real leader arms, phone and Vision Pro, calibrated and demonstrated by a person

overrides:
  - robot=arx5
  - task=cloth

variants:
  head_cam:
    - task.cameras=[head]
  wrist_cam:
    - task.cameras=[left_wrist,right_wrist]
  all_cam:
    - task.cameras=[head,left_wrist,right_wrist]

stages:
  - kind: person
    id: setup
    needs_person: >-
      Power the robot and check its stop button. Plug the left leader arm's adapter in first
      (/dev/ttyUSB0), then the right one's (/dev/ttyUSB1); start Tracking Streamer on the Vision
      Pro (192.168.1.30); mount the phone on the backpack, on the backpack's Wi-Fi. Other ports
      or addresses: edit them in this recipe first.

  - kind: calibrate
    id: calibrate_arms
    device: arms
    overrides:
      - operator=hardware
      - leader_arm.ports.left_arm=/dev/ttyUSB0
      - leader_arm.ports.right_arm=/dev/ttyUSB1
    needs_person: >-
      Stand at the leader arms: for each arm, hold it in the pose the terminal shows (the
      follower's home pose) and press Enter.

  - kind: calibrate
    id: calibrate_phone
    device: webxr
    overrides:
      - operator=hardware
    needs_person: >-
      Put on the backpack. Open the address the terminal shows on the phone (or scan its QR
      code), tap Start AR, stand still, then turn in place slowly through a full turn.

  - kind: record
    attended: true
    episodes: 125      # the paper's cloth demonstrations (33 + 31 + 28 + 33 by cloth colour and basket side)
    overrides:
      - operator=hardware
      - modules=[arms,base,head]
      - leader_arm.ports.left_arm=/dev/ttyUSB0
      - leader_arm.ports.right_arm=/dev/ttyUSB1
      - modules.head.headset_ip=192.168.1.30
    needs_person: >-
      Wear the backpack and the Vision Pro, hold the leader arms, and demonstrate the task: pick
      the cloth and place it in the basket, changing the cloth's colour and the basket's side
      between episodes. In the live view: s starts an episode, y or Enter ends it as a success,
      f as a failure, d discards it, q quits (the next run goes on from the episodes there).

  - kind: train
    overrides:
      - policy.max_steps=20000

  - kind: deploy
    episodes: 25
    needs_person: >-
      Stay at the robot's stop button. Before each rollout put the cloth and the basket in a new
      place, and judge each rollout as the terminal asks.
