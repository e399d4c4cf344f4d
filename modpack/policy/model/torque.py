"""Torque tokens: causal 1-D convolutions over each arm's joint-effort history (after Lee et
al., ICRA 2019), one token per arm. Causal: the output at a step sees that step and earlier
ones only, and the token is the last step's, so the token is the history up to the anchor."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class CausalConv1d(nn.Conv1d):
    def __init__(self, channels_in: int, channels_out: int, kernel: int, dilation: int):
        super().__init__(channels_in, channels_out, kernel, dilation=dilation)
        self.left = (kernel - 1) * dilation

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return super().forward(F.pad(x, (self.left, 0)))


class TorqueEncoder(nn.Module):
    """(B x arms x history x joints) -> (B x arms x n_emb); the arms share the weights."""

    def __init__(self, joints: int, channels: int, n_emb: int, history: int):
        super().__init__()
        layers, c_in, dilation = [], joints, 1
        while dilation < history:  # the receptive field covers the whole history
            layers += [CausalConv1d(c_in, channels, 3, dilation), nn.Mish()]
            c_in, dilation = channels, dilation * 2
        self.convs = nn.Sequential(*layers) if layers else nn.Identity()
        self.out = nn.Linear(c_in, n_emb)
        self.joints = joints

    def forward(self, torque: torch.Tensor) -> torch.Tensor:
        b, arms, history, joints = torque.shape
        x = torque.reshape(b * arms, history, joints).transpose(1, 2)
        x = self.convs(x)[:, :, -1]
        return self.out(x).reshape(b, arms, -1)
