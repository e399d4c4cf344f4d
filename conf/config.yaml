# Primary config: what `modpack <stage>` composes before applying your overrides.
defaults:
  - schema/modpack@_here_
  - robot: arx5
  - leader_arm: null      # null: the robot's default_leader_arm is used
  - modules: []
  - gains: paper
  - task: cloth
  - record: default
  - policy: diffusion
  - operator: hardware
  - bus: local
  - _self_

duration: null      # s, stop after this long; null runs until Ctrl-C
dashboard: true     # live dashboard while running
episodes: null      # modpack record: episodes to record unattended (each `duration` s long); null: you start and stop them
