# A simulated operator: scripted joint sweeps, a square walk and a head turn, for tests and the demo.
defaults:
  - /schema/operator@_here_
  - _self_

kind: scripted
scripted:
  rate_hz: 100.0
  arm_amplitude: 0.25
  arm_period: 4.0
  base_side: 0.5
  base_speed: 0.2
  head_amplitude: 0.3
  head_period: 6.0
  seed: 0
  expert: true          # with task=cloth/box and modules=[arms,base,head] in sim: the task's expert
  expert_rate_hz: 50.0
