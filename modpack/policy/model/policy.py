"""The transformer diffusion policy (paper section 3.3 and appendix "Policy").

Observation tokens: one per image and observation step (a ViT over each camera's image, the
weights shared by the cameras, each camera and step with its own learned embedding), one per
step of proprioception, one per arm of the torque history (causal convolutions). The DiT
denoises a chunk of `policy.horizon` actions while cross-attending to those tokens. Trained
with the DDPM objective (predict the added noise), sampled with DDIM in
`policy.num_inference_steps` steps (diffusers' schedulers). Everything that depends only on
the observation (the encoders, every block's cross-attention keys and values) is computed once
per chunk, not once per denoising step.
"""

from __future__ import annotations

import contextlib
from dataclasses import asdict, dataclass
from typing import Callable, Iterator, Optional

import torch
import torch.nn.functional as F
from diffusers import DDIMScheduler, DDPMScheduler
from torch import nn

from modpack.policy.errors import PolicyError
from modpack.policy.model.dit import DiT
from modpack.policy.model.normalizer import RangeNormalizer, StandardNormalizer
from modpack.policy.model.torque import TorqueEncoder
from modpack.policy.model.vit import build_encoder, resolve

#: CLIP's image normalisation (also what the random-init encoders are trained with)
IMAGE_MEAN = (0.48145466, 0.4578275, 0.40821073)
IMAGE_STD = (0.26862954, 0.26130258, 0.27577711)


@dataclass(frozen=True)
class PolicyShape:
    """The tensor shapes a policy is built for (from the dataset's ObservationSpec)."""
    images: tuple[str, ...]  # image inputs, in order
    proprio_dim: int
    torque_arms: int
    torque_joints: int
    torque_history: int
    action_dim: int
    horizon: int
    n_obs_steps: int
    encoder: str  # resolved policy.vision_encoder
    image_size: int
    encoder_layers: Optional[int] = None

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def for_spec(cls, spec, p, device_type: str, proprio_dim: int, torque_arms: int, torque_joints: int) -> "PolicyShape":
        """The shape of a policy for an ObservationSpec and the policy config, on this device."""
        encoder, image_size, layers = resolve(p, device_type)
        return cls(images=tuple(i.name for i in spec.images), proprio_dim=proprio_dim, torque_arms=torque_arms,
                   torque_joints=torque_joints, torque_history=spec.torque_history, action_dim=spec.action_dim,
                   horizon=spec.horizon, n_obs_steps=spec.n_obs_steps, encoder=encoder, image_size=image_size,
                   encoder_layers=layers)

    @classmethod
    def from_dict(cls, d: dict) -> "PolicyShape":
        return cls(**{**d, "images": tuple(d["images"])})


#: policy fields that change the model's parameters or what they mean
MODEL_FIELDS = ("n_layer", "n_head", "n_emb", "torque_channels", "num_train_timesteps")


def model_fields(p) -> dict:
    return {k: p[k] for k in MODEL_FIELDS}


def check_policy_config(p) -> None:
    """Field combinations neither a type nor a documented range expresses (the ranges, such as
    num_inference_steps <= num_train_timesteps, are checked when the config is composed)."""
    if int(p.n_emb) % int(p.n_head):
        raise PolicyError(f"policy.n_emb ({p.n_emb}) must be a multiple of policy.n_head ({p.n_head})")
    if int(p.n_emb) % 2:
        raise PolicyError(f"policy.n_emb ({p.n_emb}) must be even (the step embedding is sine and cosine)")


def schedulers(p) -> tuple[DDPMScheduler, DDIMScheduler]:
    common = dict(num_train_timesteps=int(p.num_train_timesteps), beta_schedule="squaredcos_cap_v2",
                  clip_sample=True, prediction_type="epsilon")
    ddpm, ddim = DDPMScheduler(**common), DDIMScheduler(**common, set_alpha_to_one=True, steps_offset=0)
    ddim.set_timesteps(int(p.num_inference_steps))
    return ddpm, ddim


class DiffusionPolicy(nn.Module):
    def __init__(self, shape: PolicyShape, p, encoder_weights: Optional[str] = None,
                 say: Callable[[str], None] = print):
        super().__init__()
        check_policy_config(p)
        if not shape.images:
            raise PolicyError("task.cameras: the policy needs at least one image input")
        self.shape = shape
        n_emb = int(p.n_emb)
        self.num_inference_steps = int(p.num_inference_steps)
        self.encoder = build_encoder(shape.encoder, shape.image_size, encoder_weights, shape.encoder_layers, say=say)
        self.image_proj = nn.Linear(self.encoder.width, n_emb)
        self.image_embed = nn.Parameter(torch.randn(shape.n_obs_steps, len(shape.images), n_emb) * 0.02)
        # every parameter takes part in the loss (DistributedDataParallel requires it)
        if shape.proprio_dim:
            self.proprio_proj = nn.Linear(shape.proprio_dim, n_emb)
            self.proprio_embed = nn.Parameter(torch.randn(shape.n_obs_steps, n_emb) * 0.02)
        self.torque = (TorqueEncoder(shape.torque_joints, int(p.torque_channels), n_emb, shape.torque_history)
                       if shape.torque_arms else None)
        if self.torque is not None:
            self.torque_embed = nn.Parameter(torch.randn(shape.torque_arms, n_emb) * 0.02)
        self.memory_norm = nn.LayerNorm(n_emb)
        self.dit = DiT(shape.action_dim, shape.horizon, n_emb, int(p.n_layer), int(p.n_head), float(p.dropout))
        self.action_norm = RangeNormalizer(shape.action_dim)
        self.proprio_norm = StandardNormalizer(shape.proprio_dim)
        self.torque_norm = StandardNormalizer(shape.torque_joints)
        self.register_buffer("image_mean", torch.tensor(IMAGE_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("image_std", torch.tensor(IMAGE_STD).view(1, 3, 1, 1), persistent=False)
        self.ddpm, self.ddim = schedulers(p)

    # -- observation ---------------------------------------------------------------------------
    def observation_tokens(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        """images: B x T x I x 3 x S x S uint8; proprio: B x T x P; torque: B x T x arms x H x J."""
        images = obs["images"]
        b, t, n = images.shape[:3]
        if (t, n) != (self.shape.n_obs_steps, len(self.shape.images)):
            raise PolicyError(f"observation has {t} steps of {n} images; the policy was built for "
                              f"{self.shape.n_obs_steps} (policy.n_obs_steps) of {len(self.shape.images)} (task.cameras)")
        x = images.reshape(b * t * n, *images.shape[3:]).float() / 255.0
        x = (x - self.image_mean) / self.image_std
        tokens = [self.image_proj(self.encoder(x)).reshape(b, t, n, -1) + self.image_embed]
        tokens[0] = tokens[0].reshape(b, t * n, -1)
        proprio = obs["proprio"].float()
        if self.shape.proprio_dim:
            tokens.append(self.proprio_proj(self.proprio_norm(proprio)) + self.proprio_embed)
        if self.torque is not None:
            torque = self.torque_norm(obs["torque"][:, -1].float())
            tokens.append(self.torque(torque) + self.torque_embed)
        return self.memory_norm(torch.cat(tokens, dim=1))

    # -- training ------------------------------------------------------------------------------
    def loss(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """DDPM: the mean squared error of the predicted noise. The batch carries its own noise
        and steps (drawn per sample by the dataset), so a run is the same on any number of
        processes."""
        actions = self.action_norm(batch["action"].float())
        noise, steps = batch["noise"].float(), batch["timestep"].long()
        noisy = self.ddpm.add_noise(actions, noise, steps)
        kv = self.dit.memory_kv(self.observation_tokens(batch))
        return F.mse_loss(self.dit(noisy, steps, kv), noise)

    def forward(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """The training loss (what DistributedDataParallel wraps)."""
        return self.loss(batch)

    # -- inference ------------------------------------------------------------------------------
    @torch.no_grad()
    def sample(self, obs: dict[str, torch.Tensor], generator: Optional[torch.Generator] = None) -> torch.Tensor:
        """An action chunk (B x horizon x action_dim, in the robot's units) by DDIM."""
        memory = self.observation_tokens(obs)
        kv = self.dit.memory_kv(memory)  # once per chunk, reused by every step
        b = memory.shape[0]
        x = torch.randn((b, self.shape.horizon, self.shape.action_dim), generator=generator,
                        device=memory.device if generator is None else generator.device).to(memory.device)
        timesteps = [int(s) for s in self.ddim.timesteps]
        blocks_mod, out_mod = self.dit.modulations(torch.tensor(timesteps, device=memory.device))
        with one_thread_for_small_batches(memory):
            for k, step in enumerate(timesteps):  # every step's modulations computed in one batch above
                mods = ([m[k:k + 1] for m in blocks_mod], out_mod[k:k + 1])
                eps = self.dit(x, None, kv, mods)
                x = self.ddim.step(eps, step, x).prev_sample
        return self.action_norm.inverse(x)


@contextlib.contextmanager
def one_thread_for_small_batches(memory: torch.Tensor) -> Iterator[None]:
    """One CPU thread for the denoising steps of a small batch: their matrices are so small
    (16 tokens) that a second thread costs more in synchronisation than it gives (a 16 x 128 by
    128 x 512 product took 64 us on one thread and 148 us on two, on this project's 2-core
    machine). The encoder's large products keep every thread."""
    if memory.device.type != "cpu" or memory.shape[0] > 4 or torch.get_num_threads() == 1:
        yield
        return
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)
