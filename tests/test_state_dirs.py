"""Where calibrations and pairings go (issue 19): one folder, $XDG_CONFIG_HOME/modpack, holds a
user's state; what emulated or scripted devices calibrate or pair goes under its `emulated/`
subfolder, so a run with the real devices never reads it and an emulated run never overwrites
the real files; a file at the old place (~/.modpack/calibration, ~/.config/modpack/
webxr_calibration.yaml) is moved on first use with one line saying where to.

Every test runs in the empty temporary HOME (and XDG folders inside it) that conftest.py sets.
"""

from __future__ import annotations

import functools
import os
from pathlib import Path
from unittest import mock

import numpy as np
import pytest
from typer.testing import CliRunner

from modpack import paths
from modpack.cli.main import app
from modpack.config import compose
from modpack.modules.arms import calibration as arms_calibration
from modpack.modules.arms import setup as arms_setup
from modpack.modules.arms.module import ArmsModule
from modpack.modules.base.calibration import load_calibration, load_geometry, save_calibration
from modpack.modules.base.frames import PhoneGeometry, phone_pose, upright
from modpack.modules.base.module import BaseModule
from tests.conftest import free_port, wait_for

HARDWARE_ARMS = ["robot=arx5", "modules=[arms]", "leader_arm.ports.left_arm=/dev/ttyUSB0",
                 "leader_arm.ports.right_arm=/dev/ttyUSB1"]  # operator=hardware: leader_arm.backend=auto is the real servos
EMULATED_ARMS = ["robot=arx5", "modules=[arms]", "leader_arm.backend=sim"]
IPHONE17 = [-0.004, 0.019, -0.055]


@functools.lru_cache(maxsize=None)
def _composed(overrides: tuple) -> object:
    return compose(list(overrides))


def cfg_of(overrides) -> object:
    """The composed config (once per set of overrides: composing takes seconds on a loaded
    machine, and a config holds no resolved path: each is resolved when it is used)."""
    return _composed(tuple(overrides))


def config_home() -> Path:
    return Path(os.environ["XDG_CONFIG_HOME"]) / "modpack"


def real_arms_file() -> Path:
    return config_home() / "calibration" / "arx5_6dof.yaml"


def emulated_arms_file() -> Path:
    return config_home() / "emulated" / "calibration" / "arx5_6dof.yaml"


def legacy_arms_file(home: Path) -> Path:
    return home / ".modpack" / "calibration" / "arx5_6dof.yaml"


def write_arms_calibration(path: Path, port: str, serial) -> None:
    """A calibration of both arx5 leader arms (the default mounting) taken on `port`."""
    cfg = cfg_of(HARDWARE_ARMS)
    motors = arms_setup.load_leader(cfg)
    servos = tuple({"id": r.bus_id, "model": r.model_number} for r in motors.servos)
    arms = {arm: arms_calibration.ArmCalibration(arms_setup.default_mapping(cfg, motors, arm), port, serial, servos)
            for arm in arms_setup.leader_arms(cfg)}
    arms_calibration.save(path, motors.name, arms)


def write_webxr_calibration(path: Path, p_u, noise: float) -> None:
    """A WebXR calibration file fitted on a synthetic turn (noise 0: what the scripted phone gives)."""
    from modpack.modules.base.calibration import TurnRecorder

    true = PhoneGeometry.make(IPHONE17, [90, 0, 180], p_u)
    recorder = TurnRecorder(true.with_operator_offset([0, 0, 0]))
    rng = np.random.default_rng(0)
    for yaw in 0.3 + np.radians(360) * np.linspace(0, 1, 300):
        p, q = phone_pose(upright(0.4, -0.2, yaw, 0.1), true)
        recorder.add(p + rng.normal(0, noise, 3) if noise else p, q)
    save_calibration(path, recorder.fit(180, 0.01), "iphone17", IPHONE17, [90, 0, 180])


def mappings(overrides):
    cfg = cfg_of(overrides)
    motors = arms_setup.load_leader(cfg)
    return arms_setup.arm_mappings(cfg, motors, arms_setup.leader_arms(cfg))


# --------------------------------------------------------------------------- the standard places
def test_state_dir_follows_xdg_config_home(hermetic_home, tmp_path, monkeypatch):
    assert paths.state_dir("calibration") == hermetic_home / ".config" / "modpack" / "calibration"
    elsewhere = tmp_path / "cfg"
    monkeypatch.setenv("XDG_CONFIG_HOME", str(elsewhere))
    assert paths.state_dir("calibration") == elsewhere / "modpack" / "calibration"
    assert paths.state_dir("calibration", emulated=True) == elsewhere / "modpack" / "emulated" / "calibration"
    assert paths.state_dir("webxr", emulated=True) == elsewhere / "modpack" / "emulated" / "webxr"
    # the configs' null defaults resolve there, for each kind of device
    hardware = cfg_of(["robot=arx5", "modules=[arms,base]", "leader_arm.ports.left_arm=/dev/ttyUSB0",
                        "leader_arm.ports.right_arm=/dev/ttyUSB1"])
    scripted = cfg_of(["robot=arx5", "modules=[arms,base]", "operator=scripted"])
    assert ArmsModule.calibration_files(hardware) == [elsewhere / "modpack" / "calibration" / "arx5_6dof.yaml"]
    assert BaseModule.calibration_files(hardware) == [elsewhere / "modpack" / "calibration" / "webxr_calibration.yaml"]
    assert ArmsModule.calibration_files(scripted) == [elsewhere / "modpack" / "emulated" / "calibration" / "arx5_6dof.yaml"]
    assert BaseModule.calibration_files(scripted) == [elsewhere / "modpack" / "emulated" / "calibration" / "webxr_calibration.yaml"]
    # a relative XDG_CONFIG_HOME is invalid (XDG spec): the default is used
    monkeypatch.setenv("XDG_CONFIG_HOME", "relative/dir")
    assert paths.config_home() == hermetic_home / ".config" / "modpack"
    monkeypatch.delenv("XDG_CONFIG_HOME")
    assert paths.config_home() == hermetic_home / ".config" / "modpack"
    with pytest.raises(ValueError, match="unknown kind"):
        paths.state_dir("pairings")


def test_a_path_the_user_sets_is_used_as_given(tmp_path):
    cfg = cfg_of([*EMULATED_ARMS, f"modules.arms.calibration_dir={tmp_path / 'mine'}"])
    assert arms_setup.calibration_file(cfg) == tmp_path / "mine" / "arx5_6dof.yaml"
    cfg = cfg_of(["robot=arx5", "modules=[base]", "operator=scripted", f"modules.base.calibration={tmp_path / 'c.yaml'}"])
    assert BaseModule.calibration_files(cfg) == [tmp_path / "c.yaml"]
    assert paths.configured_dir(str(tmp_path / "w"), "webxr", emulated=True) == tmp_path / "w"
    assert paths.configured_dir("~/w", "webxr") == Path.home() / "w"
    off = cfg_of(["robot=arx5", "modules=[base]", "modules.base.calibration=''"])
    assert BaseModule.calibration_files(off) == []
    assert "calibration off" in load_geometry(off.modules.base).source


# --------------------------------------------------------------------------- arms
@pytest.mark.slow  # the emulator / the scripted phone: a real process
def test_emulated_calibrate_arms_writes_the_emulated_place_and_hardware_reads_only_the_real_one(hermetic_home):
    real = real_arms_file()
    write_arms_calibration(real, "/dev/ttyUSB0", "FT1234")
    before = real.read_bytes()
    result = CliRunner().invoke(app, ["calibrate", "arms", "robot=arx5", "leader_arm.backend=sim", "--yes"])
    assert result.exit_code == 0, result.output
    emulated = emulated_arms_file()
    assert emulated.is_file(), result.output
    assert arms_calibration.load(emulated, "arx5_6dof", 6)["left_arm"].port.startswith("/dev/pts/")
    assert real.read_bytes() == before  # the real arms' calibration is untouched
    assert not (hermetic_home / ".modpack").exists()
    # a run with the real arms reads the real file, an emulated one the emulator's
    _, cals, note = mappings(HARDWARE_ARMS)
    assert note == f"calibrated ({real})" and cals["left_arm"].adapter_serial == "FT1234"
    _, cals, note = mappings(EMULATED_ARMS)
    assert note == f"calibrated ({emulated})" and cals["left_arm"].adapter_serial is None
    # and with no real calibration, the real arms refuse to start rather than take the emulator's
    real.unlink()
    with pytest.raises(arms_setup.ArmsConfigError, match=f"no calibration at {real}: run `modpack calibrate arms"):
        mappings(HARDWARE_ARMS)


def test_legacy_arms_calibration_moves_once_with_a_message(hermetic_home, capfd):
    legacy = legacy_arms_file(hermetic_home)
    write_arms_calibration(legacy, "/dev/ttyUSB0", "FT1234")
    text = legacy.read_text()
    # an emulated run leaves a real arm's file where it is (and does not read it)
    assert mappings(EMULATED_ARMS)[2].startswith("uncalibrated")
    assert legacy.is_file() and capfd.readouterr().err == ""
    # the first run with the real arms finds it, moves it, and says where to, in one line
    _, cals, note = mappings(HARDWARE_ARMS)
    err = capfd.readouterr().err.strip().splitlines()
    assert err == [f"modpack: moved {legacy} to {real_arms_file()}"]
    assert note == f"calibrated ({real_arms_file()})" and cals["right_arm"].adapter_serial == "FT1234"
    assert real_arms_file().read_text() == text
    assert not (hermetic_home / ".modpack").exists()  # the emptied old folder is gone
    # the next run: the same file, and nothing more to say
    assert mappings(HARDWARE_ARMS)[2] == note
    assert capfd.readouterr().err == ""


def test_legacy_arms_calibration_from_the_emulator_is_not_taken_for_the_real_arms(hermetic_home, capfd):
    legacy = legacy_arms_file(hermetic_home)
    write_arms_calibration(legacy, "/dev/pts/2", None)  # what the issue's `calibrate arms` on the emulator wrote
    with pytest.raises(arms_setup.ArmsConfigError, match=f"no calibration at {real_arms_file()}"):
        mappings(HARDWARE_ARMS)
    err = capfd.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"modpack: moved {legacy} to {emulated_arms_file()} (the emulator wrote it")
    assert not legacy.exists() and not real_arms_file().exists()
    assert mappings(EMULATED_ARMS)[2] == f"calibrated ({emulated_arms_file()})"


def test_a_legacy_file_that_cannot_move_is_read_where_it_is(hermetic_home, capfd):
    legacy = legacy_arms_file(hermetic_home)
    write_arms_calibration(legacy, "/dev/ttyUSB0", "FT1234")
    with mock.patch("modpack.paths.os.rename", side_effect=PermissionError(13, "Permission denied")):
        _, cals, note = mappings(HARDWARE_ARMS)
    assert note == f"calibrated ({legacy})" and cals["left_arm"].adapter_serial == "FT1234"
    err = capfd.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"reading {legacy}" in err[0] and "Permission denied" in err[0]
    assert legacy.is_file() and not real_arms_file().exists()


# --------------------------------------------------------------------------- base (WebXR phone)
@pytest.mark.slow  # the emulator / the scripted phone: a real process
def test_calibrate_webxr_scripted_leaves_the_real_calibration_alone():
    real = config_home() / "calibration" / "webxr_calibration.yaml"
    write_webxr_calibration(real, [0.31, 0.05, 0.0], noise=0.001)
    before = real.read_bytes()
    result = CliRunner().invoke(app, [
        "calibrate", "webxr", "operator=scripted", "modules.base.host=127.0.0.1", f"modules.base.port={free_port()}",
        "modules.base.scripted.calibration_turn=200", "modules.base.scripted.stand=0.2", "--timeout", "60"])
    assert result.exit_code == 0, result.output
    emulated = config_home() / "emulated" / "calibration" / "webxr_calibration.yaml"
    assert load_calibration(emulated).turn_deg >= 180
    assert real.read_bytes() == before
    assert (config_home() / "emulated" / "webxr" / "cert.pem").is_file()  # the scripted phone's certificate
    assert not (config_home() / "webxr").exists()  # the real phone's folder is not touched
    assert not (Path.home() / ".config" / "modpack" / "webxr_calibration.yaml").exists()
    # the base module with a real phone reports the real calibration, with the scripted phone the scripted one
    hardware = cfg_of(["robot=arx5", "modules=[base]"])
    assert BaseModule.calibration_files(hardware) == [real]
    assert load_geometry(hardware.modules.base).geometry.operator_offset[:2] == pytest.approx([0.31, 0.05], abs=0.005)
    scripted = cfg_of(["robot=arx5", "modules=[base]", "operator=scripted"])
    assert load_geometry(scripted.modules.base, emulated=True).geometry.operator_offset[:2] == pytest.approx(
        [0.30, 0.0], abs=0.005)


@pytest.mark.slow  # the emulator / the scripted phone: a real process
def test_scripted_teleop_pairs_in_the_emulated_place():
    """What `make demo` runs (a scripted teleop with the base module): the scripted phone's
    certificate and pairing go to emulated/webxr, the real phone's pairing.json is kept."""
    real_pairing = config_home() / "webxr" / "pairing.json"
    real_pairing.parent.mkdir(parents=True)
    real_pairing.write_text('{"session": "the real phone"}')
    cfg = cfg_of(["robot=arx5", "modules=[base]", "operator=scripted", "dashboard=false",
                   "modules.base.host=127.0.0.1", f"modules.base.port={free_port()}"])
    module = BaseModule(cfg, mock.MagicMock(), "base")
    emulated = config_home() / "emulated" / "webxr"
    try:
        module.setup()
        assert wait_for(lambda: (emulated / "pairing.json").is_file() or module.phone.poll() is not None, 60)
        assert (emulated / "pairing.json").is_file(), module._phone_error()
    finally:
        module.teardown()
    assert (emulated / "cert.pem").is_file()
    assert real_pairing.read_text() == '{"session": "the real phone"}'
    assert sorted(p.name for p in real_pairing.parent.iterdir()) == ["pairing.json"]


def test_legacy_webxr_calibration_moves_to_the_xdg_place(hermetic_home, tmp_path, monkeypatch, capfd):
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "cfg"))  # the old code ignored it: ~/.config
    legacy = hermetic_home / ".config" / "modpack" / "webxr_calibration.yaml"
    write_webxr_calibration(legacy, [0.32, 0.04, 0.0], noise=0.001)
    cfg = cfg_of(["robot=arx5", "modules=[base]"])
    loaded = load_geometry(cfg.modules.base)
    target = tmp_path / "cfg" / "modpack" / "calibration" / "webxr_calibration.yaml"
    assert capfd.readouterr().err.strip().splitlines() == [f"modpack: moved {legacy} to {target}"]
    assert loaded.source.startswith("calibrated ")
    assert loaded.geometry.operator_offset[:2] == pytest.approx([0.32, 0.04], abs=0.005)
    assert target.is_file() and not legacy.exists()
    assert (hermetic_home / ".config" / "modpack").is_dir()  # only ~/.modpack's emptied folders are removed


def test_legacy_webxr_calibration_from_the_scripted_phone_is_not_the_real_phones(hermetic_home, capfd):
    legacy = hermetic_home / ".config" / "modpack" / "webxr_calibration.yaml"
    write_webxr_calibration(legacy, [0.30, 0.0, 0.0], noise=0.0)  # the scripted phone: residual 0
    scripted = cfg_of(["robot=arx5", "modules=[base]", "operator=scripted"])
    assert load_geometry(scripted.modules.base, emulated=True).source.startswith("calibrated ")
    err = capfd.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "(the scripted phone fitted it" in err[0]
    assert (config_home() / "emulated" / "calibration" / "webxr_calibration.yaml").is_file()
    hardware = cfg_of(["robot=arx5", "modules=[base]"])
    assert "not calibrated" in load_geometry(hardware.modules.base).source
