"""A Vision Transformer image encoder whose parameter names are timm's `VisionTransformer`
ones, so a timm or OpenCLIP-via-timm checkpoint (e.g. `timm/vit_base_patch16_clip_224.openai`,
CLIP's ViT-B/16 image tower) loads into it unchanged, at any image size (the position
embedding is resampled to the new patch grid).

Why not timm itself: timm needs torchvision, and no torchvision build on the registries runs
beside the pinned torch 2.13 CPU build here (its native ops fail to register). The encoder is
small and its checkpoint format is timm's, so weights move freely between the two.

An image gives one token: the class token after the final norm (timm's `global_pool="token"`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import torch
import torch.nn.functional as F
from torch import nn

from modpack.policy.errors import PolicyError


@dataclass(frozen=True)
class VitSize:
    width: int
    depth: int
    heads: int
    pre_norm: bool = False  # CLIP's image tower normalises the tokens before the blocks
    quick_gelu: bool = False  # OpenAI CLIP's activation
    eps: float = 1e-6  # LayerNorm epsilon (CLIP: 1e-5)
    default_size: int = 96  # px when policy.image_size is null


SIZES = {
    "vit_tiny": VitSize(192, 12, 3),
    "vit_small": VitSize(384, 12, 6),
    "vit_base": VitSize(768, 12, 12, default_size=224),
    "clip_vit_b16": VitSize(768, 12, 12, pre_norm=True, quick_gelu=True, eps=1e-5, default_size=224),
}
PATCH = 16


#: blocks of ViT-Ti that `auto` uses on the CPU: its first 6 of 12 halve the encoding time
#: (8 images of 96 px: 53 -> 28 ms on this project's 2-core machine), which with a 3-block DiT
#: keeps one DDIM-16 chunk under 100 ms there
CPU_LAYERS = 6


def resolve_encoder(name: str, device_type: str) -> str:
    """policy.vision_encoder, with auto resolved: the paper's CLIP ViT-B/16 on a GPU, ViT-Ti on the CPU."""
    if name == "auto":
        return "clip_vit_b16" if device_type == "cuda" else "vit_tiny"
    if name not in SIZES:
        raise PolicyError(f"policy.vision_encoder: unknown encoder '{name}' (known: auto, {', '.join(SIZES)})")
    return name


def resolve_layers(name: str, layers: Optional[int], device_type: str) -> Optional[int]:
    """policy.encoder_layers: as given, else CPU_LAYERS where auto picked ViT-Ti on the CPU."""
    if layers is None and name == "auto" and device_type != "cuda":
        return CPU_LAYERS
    return layers


def resolve(p, device_type: str) -> tuple[str, int, Optional[int]]:
    """The encoder the policy config asks for on this device: (name, image size, blocks)."""
    name = resolve_encoder(str(p.vision_encoder), device_type)
    return name, int(p.image_size or SIZES[name].default_size), resolve_layers(str(p.vision_encoder), p.encoder_layers, device_type)


class QuickGELU(nn.Module):
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x * torch.sigmoid(1.702 * x)


class Attention(nn.Module):
    def __init__(self, dim: int, heads: int):
        super().__init__()
        self.heads = heads
        self.qkv = nn.Linear(dim, dim * 3)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, n, d = x.shape
        q, k, v = self.qkv(x).reshape(b, n, 3, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)
        x = F.scaled_dot_product_attention(q, k, v)
        return self.proj(x.transpose(1, 2).reshape(b, n, d))


class Mlp(nn.Module):
    def __init__(self, dim: int, hidden: int, act: nn.Module):
        super().__init__()
        self.fc1, self.act, self.fc2 = nn.Linear(dim, hidden), act, nn.Linear(hidden, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(self.act(self.fc1(x)))


class Block(nn.Module):
    def __init__(self, size: VitSize):
        super().__init__()
        act = QuickGELU() if size.quick_gelu else nn.GELU()
        self.norm1 = nn.LayerNorm(size.width, eps=size.eps)
        self.attn = Attention(size.width, size.heads)
        self.norm2 = nn.LayerNorm(size.width, eps=size.eps)
        self.mlp = Mlp(size.width, 4 * size.width, act)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.attn(self.norm1(x))
        return x + self.mlp(self.norm2(x))


class PatchEmbed(nn.Module):
    def __init__(self, width: int):
        super().__init__()
        self.proj = nn.Conv2d(3, width, kernel_size=PATCH, stride=PATCH)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.proj(x).flatten(2).transpose(1, 2)


class VisionTransformer(nn.Module):
    """Images (B x 3 x S x S, normalised) -> one token each (B x width)."""

    def __init__(self, name: str, image_size: int, layers: Optional[int] = None):
        super().__init__()
        if name not in SIZES:
            raise PolicyError(f"policy.vision_encoder: unknown encoder '{name}' (known: {', '.join(SIZES)})")
        if image_size % PATCH or image_size < 2 * PATCH:
            raise PolicyError(f"policy.image_size: {image_size} px is not a multiple of the {PATCH} px patch "
                              f"(at least {2 * PATCH})")
        size = SIZES[name]
        if layers is not None and not 1 <= layers <= size.depth:
            raise PolicyError(f"policy.encoder_layers: {name} has {size.depth} blocks, not {layers}")
        self.depth = layers or size.depth
        self.name, self.size, self.image_size = name, size, image_size
        self.width = size.width
        grid = image_size // PATCH
        self.patch_embed = PatchEmbed(size.width)
        self.cls_token = nn.Parameter(torch.zeros(1, 1, size.width))
        self.pos_embed = nn.Parameter(torch.randn(1, 1 + grid * grid, size.width) * 0.02)
        self.norm_pre = nn.LayerNorm(size.width, eps=size.eps) if size.pre_norm else nn.Identity()
        self.blocks = nn.Sequential(*[Block(size) for _ in range(self.depth)])
        self.norm = nn.LayerNorm(size.width, eps=size.eps)
        nn.init.normal_(self.cls_token, std=1e-6)
        self.apply(_init_linear)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        if images.shape[-1] != self.image_size or images.shape[-2] != self.image_size:
            raise PolicyError(f"the encoder takes {self.image_size} px images, got {tuple(images.shape[-2:])}")
        x = self.patch_embed(images)
        x = torch.cat([self.cls_token.expand(len(x), -1, -1), x], dim=1) + self.pos_embed
        x = self.blocks(self.norm_pre(x))
        return self.norm(x)[:, 0]

    # -- pretrained weights ----------------------------------------------------------------
    def load_pretrained(self, source: str) -> str:
        """Load weights from policy.encoder_weights; returns where they came from."""
        path = weights_file(source)
        state = read_state_dict(path)
        unused = ("head.", "fc_norm.", *(f"blocks.{i}." for i in range(self.depth, 64)))
        state = {k: v for k, v in state.items() if not k.startswith(unused)}
        if "pos_embed" in state:
            state["pos_embed"] = resample_pos_embed(state["pos_embed"], self.pos_embed.shape[1] - 1)
        if "norm_pre.weight" in state and not self.size.pre_norm:
            raise PolicyError(f"policy.encoder_weights: {path.name} is a pre-norm (CLIP) ViT; "
                              f"set policy.vision_encoder=clip_vit_b16")
        mine = self.state_dict()
        wrong = [f"{k} {tuple(v.shape)} (encoder has {tuple(mine[k].shape)})" for k, v in state.items()
                 if k in mine and tuple(v.shape) != tuple(mine[k].shape)]
        missing = sorted(set(mine) - set(state))
        if wrong or missing:
            detail = "; ".join(wrong[:3]) if wrong else "missing " + ", ".join(missing[:4])
            raise PolicyError(f"policy.encoder_weights: {path.name} does not fit policy.vision_encoder={self.name}: {detail}")
        self.load_state_dict({k: v for k, v in state.items() if k in mine}, strict=True)
        return str(path)


def _init_linear(m: nn.Module) -> None:
    if isinstance(m, nn.Linear):
        nn.init.trunc_normal_(m.weight, std=0.02)
        nn.init.zeros_(m.bias)


def resample_pos_embed(pos: torch.Tensor, patches: int) -> torch.Tensor:
    """A position embedding (1 x (1 + g*g) x d, class token first) resampled to `patches`."""
    have = pos.shape[1] - 1
    if have == patches:
        return pos
    old, new = int(math.isqrt(have)), int(math.isqrt(patches))
    if old * old != have or new * new != patches:
        raise PolicyError(f"policy.encoder_weights: a position embedding of {have} patches is not a square grid")
    cls, grid = pos[:, :1], pos[:, 1:].reshape(1, old, old, -1).permute(0, 3, 1, 2)
    grid = F.interpolate(grid.float(), size=(new, new), mode="bicubic", align_corners=False, antialias=True)
    return torch.cat([cls, grid.permute(0, 2, 3, 1).reshape(1, new * new, -1).to(pos.dtype)], dim=1)


HUB_FILES = ("model.safetensors", "open_clip_pytorch_model.bin", "pytorch_model.bin")


def weights_file(source: str) -> Path:
    """A weights file, or hub:<repo> found in the local Hugging Face cache (never downloaded)."""
    if source.startswith("hub:"):
        repo = source[4:]
        import os

        from huggingface_hub import try_to_load_from_cache

        for name in HUB_FILES:
            found = try_to_load_from_cache(repo, name, cache_dir=os.environ.get("HF_HUB_CACHE"))
            if isinstance(found, str):
                return Path(found)
        raise PolicyError(f"policy.encoder_weights: {repo} is not in the local Hugging Face cache "
                          f"(get it once with: huggingface-cli download {repo})")
    path = Path(source).expanduser()
    if not path.is_file():
        raise PolicyError(f"policy.encoder_weights: no file {path}")
    return path


def read_state_dict(path: Path) -> dict[str, torch.Tensor]:
    try:
        if path.suffix == ".safetensors":
            from safetensors.torch import load_file

            state = load_file(str(path))
        else:
            state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch and safetensors raise several kinds for a damaged file
        raise PolicyError(f"policy.encoder_weights: cannot read {path.name} ({type(err).__name__}: "
                          f"{str(err).splitlines()[0] if str(err) else 'damaged file'})") from None
    for key in ("state_dict", "model"):
        if isinstance(state, dict) and isinstance(state.get(key), dict):
            state = state[key]
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise PolicyError(f"policy.encoder_weights: {path.name} holds no state dict of tensors")
    return {k.removeprefix("module.").removeprefix("visual.trunk."): v for k, v in state.items()}


def build_encoder(name: str, image_size: int, weights: Optional[str], layers: Optional[int] = None,
                  say=print) -> VisionTransformer:
    encoder = VisionTransformer(name, image_size, layers)
    if weights:
        encoder.load_pretrained(weights)
    else:
        blocks = f" ({encoder.depth} of {SIZES[name].depth} blocks)" if encoder.depth != SIZES[name].depth else ""
        say(f"image encoder {name}{blocks} at {encoder.image_size} px: random initialisation "
            f"(set policy.encoder_weights to a file or hub:<repo> for pretrained weights)")
    return encoder
