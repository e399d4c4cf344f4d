"""The diffusion policy's pieces: shapes and the errors that name a config field, the
observation computed once per chunk (the same actions as recomputing it every step), causal
torque convolutions, and pretrained encoder weights from a file and from a local hub cache."""

from __future__ import annotations

import pytest
import torch
from safetensors.torch import save_file

from modpack.config import compose
from modpack.config.compose import ConfigError
from modpack.policy.errors import PolicyError
from modpack.policy.model.policy import DiffusionPolicy, PolicyShape
from modpack.policy.model.torque import TorqueEncoder
from modpack.policy.model.vit import VisionTransformer, build_encoder

SHAPE = PolicyShape(images=("head", "head_depth"), proprio_dim=5, torque_arms=2, torque_joints=3, torque_history=8,
                    action_dim=4, horizon=6, n_obs_steps=2, encoder="vit_tiny", image_size=32, encoder_layers=1)


def _policy(*overrides, shape=SHAPE):
    cfg = compose(["robot=arx5", "task=cloth", "policy.n_layer=2", "policy.n_emb=32", "policy.num_inference_steps=4",
                   *overrides])
    return DiffusionPolicy(shape, cfg.policy, say=lambda line: None)


def _obs(b=3, shape=SHAPE):
    g = torch.Generator().manual_seed(0)
    return {"images": torch.randint(0, 255, (b, shape.n_obs_steps, len(shape.images), 3, 32, 32), generator=g).to(torch.uint8),
            "proprio": torch.randn(b, shape.n_obs_steps, shape.proprio_dim, generator=g),
            "torque": torch.randn(b, shape.n_obs_steps, shape.torque_arms, shape.torque_history, shape.torque_joints, generator=g),
            "action": torch.randn(b, shape.horizon, shape.action_dim, generator=g),
            "noise": torch.randn(b, shape.horizon, shape.action_dim, generator=g),
            "timestep": torch.randint(0, 100, (b,), generator=g)}


def test_loss_is_a_scalar_and_a_chunk_has_the_layouts_shape():
    policy = _policy()
    obs = _obs()
    loss = policy.loss(obs)
    assert loss.ndim == 0 and torch.isfinite(loss)
    loss.backward()
    assert all(p.grad is not None for p in policy.encoder.parameters() if p.requires_grad)
    chunk = policy.eval().sample(obs, generator=torch.Generator().manual_seed(1))
    assert chunk.shape == (3, 6, 4) and torch.isfinite(chunk).all()


def test_the_observation_is_computed_once_per_chunk_and_gives_the_same_actions():
    policy = _policy().eval()
    obs = _obs(b=2)
    calls = []
    policy.dit.blocks[0].kv_cross.register_forward_hook(lambda *a: calls.append(1))
    cached = policy.sample(obs, generator=torch.Generator().manual_seed(3))
    assert len(calls) == 1  # one key/value projection of the observation for all 4 DDIM steps
    with torch.no_grad():  # the same chunk with everything recomputed at every step
        x = torch.randn((2, 6, 4), generator=torch.Generator().manual_seed(3))
        for step in policy.ddim.timesteps:
            kv = policy.dit.memory_kv(policy.observation_tokens(obs))
            eps = policy.dit(x, torch.full((2,), int(step)), kv)
            x = policy.ddim.step(eps, int(step), x).prev_sample
        naive = policy.action_norm.inverse(x)
    assert torch.allclose(cached, naive, atol=1e-5)


@pytest.mark.parametrize("overrides", [["policy.n_emb=30"], ["policy.n_emb=21", "policy.n_head=3"]])
def test_a_bad_combination_names_its_field(overrides):
    with pytest.raises(PolicyError, match="policy.n_emb"):
        _policy(*overrides)


@pytest.mark.parametrize("override, field", [("policy.num_inference_steps=200", "policy.num_inference_steps"),
                                             ("policy.n_action_steps=20", "policy.n_action_steps")])
def test_ranges_that_name_another_field_are_checked_at_compose(override, field):
    with pytest.raises(ConfigError, match=field):
        _policy(override)


def test_encoder_sizes_are_checked_when_built():
    with pytest.raises(PolicyError, match="policy.image_size"):
        VisionTransformer("vit_tiny", 40)
    with pytest.raises(PolicyError, match="policy.encoder_layers"):
        VisionTransformer("vit_tiny", 32, layers=13)
    with pytest.raises(PolicyError, match="policy.vision_encoder"):
        VisionTransformer("vit_huge", 32)
    with pytest.raises(PolicyError, match="task.cameras"):
        _policy(shape=PolicyShape(**{**SHAPE.to_dict(), "images": ()}))


def test_observation_of_the_wrong_shape_is_refused():
    policy = _policy()
    obs = _obs()
    obs["images"] = obs["images"][:, :1]
    with pytest.raises(PolicyError, match="policy.n_obs_steps"):
        policy.loss(obs)


def test_torque_convolutions_are_causal():
    enc = TorqueEncoder(joints=3, channels=8, n_emb=16, history=8)
    x = torch.randn(1, 1, 8, 3)
    y = x.clone()
    y[:, :, 5:] += 10.0  # change only the steps after step 4
    a = enc.convs(x.reshape(1, 8, 3).transpose(1, 2))
    b = enc.convs(y.reshape(1, 8, 3).transpose(1, 2))
    assert torch.allclose(a[..., :5], b[..., :5]) and not torch.allclose(a[..., 5:], b[..., 5:])


def _trained_weights():
    torch.manual_seed(7)
    source = VisionTransformer("vit_tiny", 32, layers=2)
    state = dict(source.state_dict())
    state["head.weight"] = torch.zeros(10, 192)  # a classifier head, as timm checkpoints have: ignored
    return source, state


def test_weights_load_from_a_safetensors_or_torch_file_written_here(tmp_path):
    source, state = _trained_weights()
    save_file(state, str(tmp_path / "vit.safetensors"))
    torch.save({"state_dict": state}, tmp_path / "vit.pt")
    for name in ("vit.safetensors", "vit.pt"):
        loaded = build_encoder("vit_tiny", 32, str(tmp_path / name), layers=2, say=lambda line: None)
        for (k, a), b in zip(source.state_dict().items(), loaded.state_dict().values()):
            assert torch.equal(a, b), k
    bigger = build_encoder("vit_tiny", 64, str(tmp_path / "vit.pt"), layers=2, say=lambda line: None)
    assert bigger.pos_embed.shape[1] == 1 + 16  # resampled from a 2x2 to a 4x4 patch grid
    assert torch.allclose(bigger.pos_embed[0, 0], source.pos_embed[0, 0])


def test_bad_weights_are_one_line(tmp_path):
    _, state = _trained_weights()
    save_file(state, str(tmp_path / "vit.safetensors"))
    with pytest.raises(PolicyError, match="does not fit policy.vision_encoder=vit_small"):
        build_encoder("vit_small", 32, str(tmp_path / "vit.safetensors"), layers=2, say=lambda line: None)
    (tmp_path / "broken.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(PolicyError, match="cannot read broken.pt"):
        build_encoder("vit_tiny", 32, str(tmp_path / "broken.pt"), say=lambda line: None)
    with pytest.raises(PolicyError, match="no file"):
        build_encoder("vit_tiny", 32, str(tmp_path / "absent.pt"), say=lambda line: None)


def test_hub_weights_come_from_the_local_cache_only(tmp_path, monkeypatch):
    source, state = _trained_weights()
    monkeypatch.setenv("HF_HUB_CACHE", str(tmp_path))
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    with pytest.raises(PolicyError, match="not in the local Hugging Face cache"):
        build_encoder("vit_tiny", 32, "hub:someone/vit-test", layers=2, say=lambda line: None)
    repo = tmp_path / "models--someone--vit-test"
    (repo / "refs").mkdir(parents=True)
    (repo / "refs" / "main").write_text("abc123")
    (repo / "snapshots" / "abc123").mkdir(parents=True)
    save_file(state, str(repo / "snapshots" / "abc123" / "model.safetensors"))
    loaded = build_encoder("vit_tiny", 32, "hub:someone/vit-test", layers=2, say=lambda line: None)
    assert torch.equal(loaded.cls_token, source.cls_token)


def test_random_initialisation_is_said_once():
    lines = []
    build_encoder("vit_tiny", 32, None, layers=1, say=lines.append)
    assert len(lines) == 1 and "random initialisation" in lines[0]
