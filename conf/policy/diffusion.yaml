# Transformer (DiT) diffusion policy (paper appendix "Policy"): chunk of 16, DDIM with 16 steps.
# Sized for a CPU (a 2-core one deploys it at 10 Hz); the paper's size on a GPU:
#   policy.vision_encoder=clip_vit_b16 policy.n_layer=8 policy.n_emb=256 (auto picks the encoder)
# `modpack bench train` measures both.
defaults:
  - /schema/policy@_here_
  - _self_

name: diffusion
horizon: 16
n_action_steps: 8
n_obs_steps: 2
num_inference_steps: 16
num_train_timesteps: 100
vision_encoder: auto        # clip_vit_b16 (224 px) on a GPU, vit_tiny (its first 6 blocks) at 96 px on the CPU
n_layer: 3
n_head: 4
n_emb: 128
lr: 0.0001
batch_size: 64
epochs: 300
