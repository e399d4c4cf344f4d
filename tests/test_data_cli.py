"""`modpack data` on a small recorded dataset: listing, labelling, removing, and one line with
exit code 2 for every bad input."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from modpack.bus.messages import JointState
from modpack.cli.main import app
from modpack.recording import layout
from modpack.recording.stream_writer import StreamWriter
from tests.test_record_storage import SETTINGS

runner = CliRunner()


@pytest.fixture
def dataset(tmp_path):
    ds = tmp_path / "cloth"
    layout.open_dataset(ds, "cloth")
    for k in range(3):
        ep = layout.create_episode(ds, layout.next_episode_name(ds), {"outcome": "success" if k else None,
                                                                      "duration_s": 1.0, "streams": ["state/left_arm"]})
        w = StreamWriter(ep, "state/left_arm", SETTINGS)
        for i in range(50):
            m = JointState(position=np.zeros(6), velocity=np.zeros(6), effort=np.zeros(6), gripper=np.zeros(1))
            m.seq = i + 1
            w.add(m, i * 0.02)
        w.finish()
        if k < 2:
            layout.write_commit(ep, {"episode": ep.name})
    return tmp_path


def _run(*args):
    return runner.invoke(app, list(args))


def test_ls_info_label_rm(dataset):
    root = str(dataset)
    out = _run("data", "ls", "--root", root)
    assert out.exit_code == 0 and "cloth" in out.output
    out = _run("data", "ls", "cloth", "--root", root)
    assert out.exit_code == 0 and "UNCOMMITTED" in out.output and "unlabelled" in out.output
    out = _run("data", "info", "cloth", "2", "--root", root)
    assert out.exit_code == 0 and "state/left_arm" in out.output and "50" in out.output
    assert _run("data", "label", "cloth", "1", "failure", "--root", root).exit_code == 0
    assert layout.episode_attrs(dataset / "cloth" / "episode_000001")["outcome"] == "failure"
    assert _run("data", "rm", "cloth", "2", "--yes", "--root", root).exit_code == 0
    assert layout.episode_names(dataset / "cloth") == ["episode_000001", "episode_000003"]


def test_check_fails_on_an_uncommitted_episode_until_recovered(dataset):
    root = str(dataset)
    out = _run("data", "check", "cloth", "--root", root)
    assert out.exit_code == 2 and "episode_000003" in out.output and "--recover" in out.output
    out = _run("data", "check", "cloth", "--root", root, "--recover")
    assert out.exit_code == 0 and "recovered episode_000003" in out.output and "3 of 3 episodes ok" in out.output


@pytest.mark.parametrize("args, message", [
    (["data", "ls", "nope"], "no dataset at"),
    (["data", "info", "cloth", "9"], "has no episode 'episode_000009'"),
    (["data", "label", "cloth", "1", "great"], "outcome 'great' is not one of success, failure, discard"),
    (["data", "label", "cloth", "3", "success"], "is not committed"),
    (["data", "view", "cloth", "1", "--save", "out.txt"], "must end in .rrd"),
    (["data", "export", "cloth", "--out", "x", "--format", "csv"], "one of replay-buffer, lerobot"),
    (["data", "export", "cloth", "--out", "x", "--include", "discard"], "no committed episode"),
    (["data", "check", "cloth", "--recover", "--discard"], "exclude each other"),
])
def test_bad_input_is_one_line_and_exit_2(dataset, args, message, monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    out = _run(*args, "--root", str(dataset))
    assert out.exit_code == 2, out.output
    assert message in out.output and "Traceback" not in out.output


def test_view_without_a_display_says_how(dataset, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    out = _run("data", "view", "cloth", "1", "--root", str(dataset))
    assert out.exit_code == 2 and "--save out.rrd" in out.output
