"""The DiT denoiser: an action chunk's tokens attend to each other and cross-attend to the
observation tokens; the diffusion step conditions every block by adaptive LayerNorm (DiT's
adaLN-Zero, Peebles & Xie 2023: each block starts as the identity).

The observation tokens are the same for every denoising step of one chunk, so their keys and
values in every block's cross-attention are computed once per chunk (`memory_kv`) and reused
by all steps (`forward(..., kv)`).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn


def timestep_embedding(t: torch.Tensor, dim: int) -> torch.Tensor:
    """Sinusoidal embedding of diffusion steps (B,) -> (B x dim)."""
    half = dim // 2
    freqs = torch.exp(-math.log(10000.0) * torch.arange(half, device=t.device, dtype=torch.float32) / half)
    args = t.float()[:, None] * freqs[None]
    return torch.cat([torch.cos(args), torch.sin(args)], dim=-1)


def _heads(x: torch.Tensor, heads: int) -> torch.Tensor:
    b, n, d = x.shape
    return x.reshape(b, n, heads, d // heads).transpose(1, 2)


def _merge(x: torch.Tensor) -> torch.Tensor:
    b, h, n, d = x.shape
    return x.transpose(1, 2).reshape(b, n, h * d)


class DiTBlock(nn.Module):
    def __init__(self, n_emb: int, n_head: int, dropout: float):
        super().__init__()
        self.heads, self.dropout = n_head, dropout
        self.norm1 = nn.LayerNorm(n_emb, elementwise_affine=False, eps=1e-6)
        self.qkv = nn.Linear(n_emb, 3 * n_emb)
        self.proj = nn.Linear(n_emb, n_emb)
        self.norm2 = nn.LayerNorm(n_emb, elementwise_affine=False, eps=1e-6)
        self.q_cross = nn.Linear(n_emb, n_emb)
        self.kv_cross = nn.Linear(n_emb, 2 * n_emb)
        self.proj_cross = nn.Linear(n_emb, n_emb)
        self.norm3 = nn.LayerNorm(n_emb, elementwise_affine=False, eps=1e-6)
        self.mlp = nn.Sequential(nn.Linear(n_emb, 4 * n_emb), nn.GELU(approximate="tanh"), nn.Linear(4 * n_emb, n_emb))
        self.ada = nn.Sequential(nn.SiLU(), nn.Linear(n_emb, 9 * n_emb))
        nn.init.zeros_(self.ada[1].weight), nn.init.zeros_(self.ada[1].bias)
        one = torch.zeros(9, 1)
        one[[1, 4, 7]] = 1.0  # the scales' 1 + scale
        self.register_buffer("one", one, persistent=False)

    def memory_kv(self, memory: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        k, v = self.kv_cross(memory).chunk(2, dim=-1)
        return _heads(k, self.heads), _heads(v, self.heads)

    def modulation(self, cond: torch.Tensor) -> torch.Tensor:
        """(N x n_emb) step conditions -> N x 9 x n_emb: for each of the three sub-layers a
        shift, a scale (stored as 1 + scale) and a gate."""
        mod = self.ada(cond).reshape(len(cond), 9, -1)
        return mod + self.one.to(mod.dtype)

    def forward(self, x: torch.Tensor, mod: torch.Tensor, kv: tuple[torch.Tensor, torch.Tensor]) -> torch.Tensor:
        # addcmul(a, b, c) = a + b * c: one operation where a small chunk on the CPU costs
        # more in per-operation overhead than in arithmetic
        p = self.dropout if self.training else 0.0
        b1, s1, g1, b2, s2, g2, b3, s3, g3 = mod.chunk(9, dim=1)
        h = torch.addcmul(b1, self.norm1(x), s1)
        q, k, v = (_heads(a, self.heads) for a in self.qkv(h).chunk(3, dim=-1))
        x = torch.addcmul(x, g1, self.proj(_merge(F.scaled_dot_product_attention(q, k, v, dropout_p=p))))
        h = torch.addcmul(b2, self.norm2(x), s2)
        x = torch.addcmul(x, g2, self.proj_cross(_merge(F.scaled_dot_product_attention(
            _heads(self.q_cross(h), self.heads), kv[0], kv[1], dropout_p=p))))
        h = torch.addcmul(b3, self.norm3(x), s3)
        return torch.addcmul(x, g3, self.mlp(h))


class DiT(nn.Module):
    """(noisy actions B x horizon x action_dim, steps B, cached memory) -> predicted noise."""

    def __init__(self, action_dim: int, horizon: int, n_emb: int, n_layer: int, n_head: int, dropout: float = 0.0):
        super().__init__()
        self.horizon, self.action_dim, self.n_emb = horizon, action_dim, n_emb
        self.input = nn.Linear(action_dim, n_emb)
        self.pos = nn.Parameter(torch.randn(1, horizon, n_emb) * 0.02)
        self.step_mlp = nn.Sequential(nn.Linear(n_emb, n_emb), nn.SiLU(), nn.Linear(n_emb, n_emb))
        self.blocks = nn.ModuleList(DiTBlock(n_emb, n_head, dropout) for _ in range(n_layer))
        self.norm = nn.LayerNorm(n_emb, elementwise_affine=False, eps=1e-6)
        self.ada_out = nn.Sequential(nn.SiLU(), nn.Linear(n_emb, 2 * n_emb))
        self.output = nn.Linear(n_emb, action_dim)
        nn.init.zeros_(self.ada_out[1].weight), nn.init.zeros_(self.ada_out[1].bias)
        nn.init.zeros_(self.output.weight), nn.init.zeros_(self.output.bias)  # predicts 0 at first: loss 1

    def memory_kv(self, memory: torch.Tensor) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """Every block's cross-attention keys and values of the observation tokens (once a chunk)."""
        return [block.memory_kv(memory) for block in self.blocks]

    def modulations(self, steps: torch.Tensor) -> tuple[list[torch.Tensor], torch.Tensor]:
        """Everything that depends only on the diffusion step: every block's adaLN shifts,
        scales and gates, and the output's. Sampling computes them for all its steps at once."""
        cond = self.step_mlp(timestep_embedding(steps, self.n_emb))
        return [block.modulation(cond) for block in self.blocks], self.ada_out(cond).reshape(len(cond), 2, -1)

    def forward(self, actions: torch.Tensor, steps: torch.Tensor, kv: list, mods=None) -> torch.Tensor:
        """`mods`: modulations(steps) computed beforehand (sampling); None computes them."""
        blocks_mod, out_mod = mods if mods is not None else self.modulations(steps)
        x = self.input(actions) + self.pos
        for block, mod, block_kv in zip(self.blocks, blocks_mod, kv):
            x = block(x, mod, block_kv)
        shift, scale = out_mod.chunk(2, dim=1)
        return self.output(self.norm(x) * (1 + scale) + shift)
