"""`modpack train`: a tiny dataset is overfit, checkpoints round-trip to identical actions and
refuse a damaged file or another robot in one line, resume continues a run, and two gloo
processes under torchrun agree with one process on the same global batch."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from modpack.config import compose
from modpack.datasets.samples import observation_spec
from modpack.datasets.synthetic_episodes import write_dataset
from modpack.policy import checkpoint
from modpack.policy.errors import PolicyError
from modpack.policy.train import Trainer

TINY = ["task.cameras=[head]", "policy.use_depth=false", "policy.encoder_layers=1", "policy.image_size=32", "policy.n_emb=64", "policy.n_layer=2",
        "policy.batch_size=8", "policy.workers=0", "policy.warmup_steps=10", "policy.lr=2e-3"]
MODPACK = [sys.executable, "-m", "modpack.cli.main"]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    path = tmp_path_factory.mktemp("datasets") / "cloth"
    write_dataset(path, compose(["robot=arx5", "task=cloth"]), episodes=3, seconds=3.0)
    return path


def _cfg(dataset, out, *overrides):
    return compose(["robot=arx5", "task=cloth", f"train.dataset={dataset}", f"train.out={out}", *TINY, *overrides])


@pytest.fixture(scope="module")
def overfit(dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "overfit"
    cfg = _cfg(dataset, out, "policy.epochs=200", "policy.max_steps=250", "policy.val_fraction=0.34", "policy.augment=false")
    return cfg, Trainer(cfg, say=lambda line: None).run()


@pytest.mark.slow
def test_a_tiny_dataset_is_overfit(overfit):
    _, result = overfit
    first, last = result.losses[0], float(np.mean(result.losses[-20:]))
    assert first > 0.5 and last < first / 10, (first, last)
    assert result.epochs[-1].val_loss is not None and np.isfinite(result.epochs[-1].action_error)


@pytest.mark.slow
def test_the_checkpoint_holds_what_deploy_needs_and_round_trips(overfit):
    cfg, result = overfit
    ckpt = checkpoint.load(result.checkpoint)
    assert ckpt["robot"] == "arx5" and ckpt["layout"] == observation_spec(cfg).layout()
    assert checkpoint.config_of(ckpt).task.name == "cloth" and ckpt["code"]["torch"] == torch.__version__
    assert set(ckpt["stats"]) == {"action", "proprio", "torque"}
    assert ckpt["episodes"]["val"] and not set(ckpt["episodes"]["val"]) & set(ckpt["episodes"]["train"])
    loaded = checkpoint.build_policy(ckpt)
    obs = {k: v[None] for k, v in _one_sample(cfg, ckpt).items()}
    a = result.model.eval().sample(obs, generator=torch.Generator().manual_seed(5))
    b = loaded.sample(obs, generator=torch.Generator().manual_seed(5))
    assert torch.equal(a, b)
    assert not any(p.name.startswith(".latest") for p in result.checkpoint.parent.iterdir())  # no temporary left


def _one_sample(cfg, ckpt):
    from modpack.policy.data import SampleDataset, TrainingData
    from modpack.policy.frames import FrameCache

    data = TrainingData(Path(cfg.train.dataset), cfg)
    cache = FrameCache(Path(cfg.train.dataset), data.split.val, data.spec.images, 32, 4.0)
    return SampleDataset(data.split.val, data.spec, cache, 32, 100, False, 0)[(0, 3)]


def test_a_damaged_or_foreign_checkpoint_is_one_line(overfit, tmp_path):
    cfg, result = overfit
    raw = result.checkpoint.read_bytes()
    (tmp_path / "truncated.pt").write_bytes(raw[: len(raw) // 2])
    (tmp_path / "noise.pt").write_bytes(os.urandom(4096))
    torch.save({"weights": torch.zeros(3)}, tmp_path / "other.pt")
    for name, why in (("truncated.pt", "cannot be read"), ("noise.pt", "cannot be read"),
                      ("other.pt", "not a modpack policy checkpoint"), ("absent.pt", "no checkpoint")):
        with pytest.raises(PolicyError, match=why) as err:
            checkpoint.load(tmp_path / name)
        assert "\n" not in str(err.value)
    ckpt = checkpoint.load(result.checkpoint)
    rby = compose(["robot=rby1m", "task=box"])
    with pytest.raises(PolicyError, match=r"is for arx5, 26-D action.*rby1m, 21-D action") as err:
        checkpoint.check_matches(ckpt, "rby1m", observation_spec(rby).layout())
    other = [dict(s) for s in ckpt["layout"]]
    other[1]["representation"] = "pitch_yaw"
    with pytest.raises(PolicyError, match="is for arx5"):
        checkpoint.check_matches(ckpt, "arx5", other)


@pytest.mark.slow
def test_resume_continues_and_an_existing_run_is_not_overwritten(dataset, tmp_path):
    out = tmp_path / "run"
    first = Trainer(_cfg(dataset, out, "policy.epochs=2"), say=lambda line: None).run()
    steps = first.epochs[-1].step
    split = checkpoint.load(first.checkpoint)["episodes"]
    with pytest.raises(PolicyError, match="resume=true continues it"):
        Trainer(_cfg(dataset, out, "policy.epochs=3"), say=lambda line: None).run()
    with pytest.raises(PolicyError, match="other inputs or model size"):
        Trainer(_cfg(dataset, out, "policy.epochs=3", "resume=true", "policy.n_layer=3"), say=lambda line: None).run()
    with pytest.raises(PolicyError, match="base_anchor state -> command"):  # every target means another thing
        Trainer(_cfg(dataset, out, "policy.epochs=3", "resume=true", "policy.base_anchor=command"), say=lambda line: None).run()
    lines = []
    again = Trainer(_cfg(dataset, out, "policy.epochs=3", "resume=true"), say=lines.append).run()
    assert [e.epoch for e in again.epochs] == [2] and again.epochs[-1].step == steps + steps // 2
    assert any("resumed" in line for line in lines)
    resumed = checkpoint.load(out / "latest.pt")
    assert resumed["epoch"] == 2 and resumed["episodes"] == split
    lines.clear()
    done = Trainer(_cfg(dataset, out, "policy.epochs=3", "resume=true"), say=lines.append).run()
    assert done.checkpoint == out / "latest.pt" and not done.epochs and any("finished already" in x for x in lines)


@pytest.mark.slow
def test_two_gloo_processes_match_one_process(dataset, tmp_path):
    common = ["robot=arx5", "task=cloth", f"train.dataset={dataset}", *TINY, "policy.max_steps=3",
              "policy.epochs=1", "policy.val_fraction=0", "device=cpu"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    one = subprocess.run([*MODPACK, "train", *common, f"train.out={tmp_path / 'one'}"], env=env,
                         capture_output=True, text=True, timeout=300)
    assert one.returncode == 0, one.stderr[-2000:]
    torchrun = shutil.which("torchrun", path=str(Path(sys.executable).parent))
    two = subprocess.run([torchrun, "--standalone", "--nproc_per_node=2", "-m", "modpack.cli.main", "train", *common,
                          f"train.out={tmp_path / 'two'}"], env=env, capture_output=True, text=True, timeout=300)
    assert two.returncode == 0, two.stderr[-2000:]
    a, b = checkpoint.load(tmp_path / "one" / "latest.pt"), checkpoint.load(tmp_path / "two" / "latest.pt")
    assert a["step"] == b["step"] == 3
    assert abs(a["metrics"]["train_loss"] - b["metrics"]["train_loss"]) < 1e-4
    keys = [k for k in a["raw_model"] if a["raw_model"][k].numel()]
    worst = max(float((a["raw_model"][k].float() - b["raw_model"][k].float()).abs().max()) for k in keys)
    assert worst < 1e-4, worst
    moved = max(float((a["raw_model"][k].float() - a["model"][k].float()).abs().max()) for k in keys)
    assert moved > 0  # the weights did change (EMA differs from the raw weights after 3 steps)


def test_cli_bad_input_is_one_line(dataset, tmp_path):
    from typer.testing import CliRunner

    from modpack.cli.main import app

    cases = [
        (["task=cloth", f"train.dataset={tmp_path / 'none'}"], "no dataset at"),
        (["task=cloth", f"train.dataset={dataset}", "policy.outcomes=[failure]", f"train.out={tmp_path / 'o'}"],
         "no committed episode with an outcome in policy.outcomes"),
        (["task=cloth", "policy.vision_encoder=vit_huge", f"train.dataset={dataset}", f"train.out={tmp_path / 'v'}"],
         "policy.vision_encoder"),
        (["task=cloth", "policy.lr=-1"], "policy.lr"),
        (["task=cloth", f"train.dataset={dataset}", f"train.out={tmp_path / 'd'}", "device=cuda:7"], "device"),
    ]
    for args, why in cases:  # in this process (the CLI as `modpack` runs it, without paying torch's import each time)
        result = CliRunner().invoke(app, ["train", *args])
        assert result.exit_code == 2, (args, result.output[-1500:], result.exception)
        lines = [line for line in result.stderr.splitlines() if line.strip()]
        assert len(lines) == 1 and why in lines[0], (args, result.output)
    proc = subprocess.run([*MODPACK, "train", "task=cloth", f"train.dataset={tmp_path / 'none'}"],
                          capture_output=True, text=True, timeout=120)  # and once as a real command
    assert proc.returncode == 2 and proc.stderr.strip().count("\n") == 0 and "no dataset at" in proc.stderr


def test_multirun_expands_hydra_sweeps_into_one_override_list_per_run():
    from modpack.cli.stages.train import sweep

    runs = sweep(["task=cloth", "policy.lr=1e-4,3e-4", "task.cameras=[head],[head,left_wrist]"])
    assert runs == [["task=cloth", "policy.lr=0.0001", "task.cameras=[head]"],
                    ["task=cloth", "policy.lr=0.0001", "task.cameras=[head,left_wrist]"],
                    ["task=cloth", "policy.lr=0.0003", "task.cameras=[head]"],
                    ["task=cloth", "policy.lr=0.0003", "task.cameras=[head,left_wrist]"]]
    for run in runs:  # every expanded run composes
        compose(["robot=arx5", *run])


@pytest.mark.slow
def test_multirun_trains_one_run_folder_per_combination(dataset, tmp_path):
    from typer.testing import CliRunner

    from modpack.cli.main import app

    args = ["train", "task=cloth", "--multirun", "policy.lr=1e-3,2e-3", f"train.dataset={dataset}",
            f"train.out={tmp_path / 'sweep'}", *[o for o in TINY if not o.startswith("policy.lr")],
            "policy.max_steps=1", "policy.epochs=1"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, (result.output[-2000:], result.exception)
    runs = sorted(p.name for p in (tmp_path / "sweep").iterdir())
    assert len(runs) == 2 and all((tmp_path / "sweep" / r / "latest.pt").is_file() for r in runs), runs
    lrs = {float(checkpoint.config_of(checkpoint.load(tmp_path / "sweep" / r / "latest.pt")).policy.lr) for r in runs}
    assert lrs == {1e-3, 2e-3}
