"""Policy processes that misbehave on purpose, for deploy's tests (deploy.policy_process=...)."""

from __future__ import annotations

import time

import numpy as np

from modpack.deploy.policy_process import PolicyProcess


class NanPolicy(PolicyProcess):
    """The real policy for the first chunk (the safe start moves the robot), NaN from then on."""

    def infer(self, obs, p):
        actions = super().infer(obs, p)
        if self.chunks >= 1:
            actions[2:] = np.nan
        return actions


class SlowPolicy(PolicyProcess):
    """The real policy, 1.5 s late with every chunk: far longer than a chunk plays."""

    DELAY = 1.5

    def infer(self, obs, p):
        time.sleep(self.DELAY)
        return super().infer(obs, p)
