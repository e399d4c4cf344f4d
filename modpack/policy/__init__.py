"""The learning half: the diffusion policy, its training and its inference.

Everything under modpack.policy imports torch, so only the train stage and deploy's policy
process import it: a control process (bridge, modules, recorder) never does.
"""
