"""`modpack calibrate webxr` and the base module's config: bad input is one clear line and a
non-zero exit, never a traceback."""

from __future__ import annotations

import socket

import pytest
from typer.testing import CliRunner

from modpack.cli.main import app
from modpack.config import compose
from modpack.modules.base.config import validate


def _run(*args):
    result = CliRunner().invoke(app, ["calibrate", "webxr", *args])
    return result, " ".join((result.stdout + (result.stderr or "")).split())


def test_list_models_shows_the_table():
    result, text = _run("--list-models")
    assert result.exit_code == 0, text
    assert "iphone17 (default)" in text and "iphone14pro" in text and "TidyBot++" in text


@pytest.mark.parametrize("args, message", [
    (["modules.base.device_model=pixel9"], "unknown phone model 'pixel9'"),
    (["modules=[arms]"], "calibrate webxr needs the base module"),
    (["modules.base.calibration_min_turn=90"], "modules.base.calibration_min_turn: 90.0 is outside [180, 720]"),
    (["modules.base.operator_offset=[2,0,0]"], "|p_u| is more than 1 m"),
    (["modules.base.certfile=/tmp/x.pem"], "certfile and keyfile go together"),
    (["modules.base.timeout=0"], "modules.base.timeout: 0.0 is outside (0, 2]"),
    (["modules.base.prot=1"], "unknown key"),
])
def test_bad_input_is_one_line_and_exit_2(args, message):
    result, text = _run(*args)
    assert result.exit_code == 2, text
    assert message in text
    assert "Traceback" not in text
    assert result.exception is None or isinstance(result.exception, SystemExit), result.exception  # a clean exit


def test_a_busy_port_is_refused_in_one_line(tmp_path):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        result, text = _run("modules.base.host=127.0.0.1", f"modules.base.port={port}",
                            f"modules.base.state_dir={tmp_path}", "-o", str(tmp_path / "cal.yaml"))
    assert result.exit_code == 2, text
    assert f"cannot serve the phone page on 127.0.0.1:{port}" in text


def test_output_must_be_a_file(tmp_path):
    result, text = _run("-o", str(tmp_path))
    assert result.exit_code == 2 and "is a folder" in text


def test_shipped_config_is_valid_and_typed():
    cfg = compose(["modules=[base]"])
    validate(cfg.modules.base)
    assert cfg.modules.base.device_model == "iphone17"
    assert cfg.modules.base.timeout == 0.1
    from modpack.modules.base.module import BaseModule

    assert BaseModule.drives(cfg) == ["base"]
