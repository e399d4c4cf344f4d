"""The transformer diffusion policy (paper appendix "Policy"), one piece a module: the ViT
image encoder (vit.py), the causal-convolution torque encoder (torque.py), the DiT denoiser
(dit.py), the normalisers (normalizer.py) and the policy that joins them (policy.py)."""
