"""End to end with the scripted operator, through the real commands:

1. `modpack calibrate webxr operator=scripted`: the scripted phone (a phone mounted off the
   operator's centre, p_u unknown to the module) pairs with the real server and turns in place;
   the fit must recover its p_u within 5 mm.
2. `modpack teleop robot=arx5 modules=[base] operator=scripted` with that calibration: the
   scripted operator walks a square; state/base, recorded on the bus, must follow the
   operator's square within 2 cm (the corners, where the backpack phone swings on an arc, included).
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from modpack.bus import Bus, BusSettings
from modpack.bus.messages import BaseState
from modpack.config import compose
from modpack.modules.base import scripted_phone, walk as walks
from modpack.modules.base.calibration import load_calibration, load_geometry
from modpack.modules.base.messages import TELEOP_STREAM, BaseTeleop
from tests.conftest import free_port

pytestmark = pytest.mark.slow
TRUE_P_U = [0.34, 0.05, 0.0]  # the simulated operator's real offset (the module's default is 0.30, 0, 0)
RIG = [f"modules.base.scripted.operator_offset=[{TRUE_P_U[0]},{TRUE_P_U[1]},{TRUE_P_U[2]}]",
       "modules.base.scripted.noise=0.002", "modules.base.host=127.0.0.1"]


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    """Two calibrations at once (they mostly wait on the simulated operator): a good turn, and
    one where the operator stops after 120 degrees."""
    state, short_state = tmp_path_factory.mktemp("webxr"), tmp_path_factory.mktemp("webxr_short")
    path = state / "calibration.yaml"
    runs = []
    for where, turn, out in ((state, 220, path), (short_state, 120, short_state / "calibration.yaml")):
        runs.append(subprocess.Popen(
            [sys.executable, "-m", "modpack.cli.main", "calibrate", "webxr", "operator=scripted",
             f"modules.base.port={free_port()}", f"modules.base.state_dir={where}",
             f"modules.base.scripted.calibration_turn={turn}", "modules.base.scripted.stand=0.2", *RIG,
             "-o", str(out), "--timeout", "60"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
    good, short = (subprocess.CompletedProcess(r.args, r.wait(120), *r.communicate()) for r in runs)
    return good, path, state, short


def test_calibrate_webxr_recovers_p_u_from_the_scripted_phone(calibrated):
    proc, path, _, _ = calibrated
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "fit residual" in proc.stdout and "written to" in proc.stdout
    cal = load_calibration(path)
    print(f"\ncalibrate: p_u {cal.operator_offset.round(4).tolist()} (true {TRUE_P_U}), error "
          f"{np.linalg.norm(cal.operator_offset[:2] - TRUE_P_U[:2]) * 1000:.2f} mm, residual {cal.residual_rms * 1000:.2f} mm")
    assert np.linalg.norm(cal.operator_offset[:2] - TRUE_P_U[:2]) < 0.005, cal.operator_offset
    assert cal.turn_deg >= 180 and cal.residual_rms < 0.005


def test_calibrate_webxr_refuses_a_short_turn_with_the_reason(calibrated):
    *_, short = calibrated
    assert short.returncode == 1, short.stdout + short.stderr
    assert "calibration refused: the operator turned 120 deg, needs at least 180 deg" in " ".join(short.stderr.split())
    assert "Traceback" not in short.stderr
    assert not list(Path(short.args[-3]).parent.glob("*.yaml"))  # nothing written


def back_at_start(poses: list, since: float, within: float = 0.01) -> bool:
    """The newest base pose is within `within` m of the first one after `since`."""
    after = [p for t, p in list(poses) if t >= since]
    return len(after) > 1 and float(np.linalg.norm(after[-1][:2] - after[0][:2])) < within


STARVED = 0.5  # the bridge below this fraction of its rate: the host starved the trial


def walk_the_square(overrides: list, port: int, last_side_done: float) -> dict:
    """One teleop run in which the scripted operator walks the square (its fourth side done
    `last_side_done` s after the base starts driving); returns what the bus saw."""
    poses, teleop = [], []
    settings = BusSettings(robot="arx5", listen=[f"tcp/127.0.0.1:{port}"])
    with Bus(settings, "recorder") as bus:
        bus.subscribe("state/base", BaseState, lambda m: poses.append((time.monotonic(), np.array(m.pose))))
        bus.subscribe(TELEOP_STREAM, BaseTeleop,
                      lambda m: teleop.append((time.monotonic(), m.state, m.references, m.pose_age)))
        run = subprocess.Popen([sys.executable, "-m", "modpack.cli.main", "teleop", *overrides],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        try:
            deadline = time.monotonic() + 60
            driving = None
            while driving is None and time.monotonic() < deadline and run.poll() is None:
                time.sleep(0.05)
                driving = next((t for t, s, *_ in list(teleop) if s == "driving"), None)
            assert driving is not None, "the scripted phone never drove the base"
            # the walk's fourth side is done at driving + last_side_done; a base in slow motion
            # (an overloaded bridge) gets back to the start later: wait for it, 30 s at most
            nominal_end = driving + last_side_done + 1.0
            while time.monotonic() < nominal_end + 30.0 and run.poll() is None:
                if time.monotonic() >= nominal_end and back_at_start(poses, driving):
                    break
                time.sleep(0.1)
        finally:
            run.send_signal(signal.SIGINT)
            out, _ = run.communicate(timeout=60)
    bridge_row = next((line for line in out.splitlines() if "│ bridge" in line), "")
    bridge = " ".join(bridge_row.split("│")[1:3])
    try:
        bridge_hz = float(bridge.split()[-1])
    except (IndexError, ValueError):
        bridge_hz = float("nan")
    return dict(out=out, returncode=run.returncode, poses=poses, teleop=teleop, driving=driving,
                bridge_hz=bridge_hz)


def test_teleop_scripted_base_follows_the_operators_square_within_2_cm(calibrated, port):
    proc, path, state, _ = calibrated
    assert proc.returncode == 0, proc.stdout + proc.stderr
    # base.timeout is widened from 0.1 s: this shared 2-core machine stalls processes for
    # 100-300 ms under load, and every stale hold re-references (by design), which would
    # shorten the square. The 100 ms rule itself is tested in test_base_module.py.
    # The walk is at 0.2 m/s with a pause at each corner: the simulated base advances by the
    # bridge's nominal tick, so an overloaded bridge (300 Hz instead of 500) moves it in slow
    # motion, and a faster walk would then be left behind and have its corners cut.
    overrides = ["robot=arx5", "modules=[base]", "operator=scripted", "duration=90", "dashboard=false",
                 "bus.listen=[tcp/127.0.0.1:0]", f"bus.connect=[tcp/127.0.0.1:{port}]", "bus.ready_timeout=60",
                 f"modules.base.port={free_port()}", f"modules.base.state_dir={state}",
                 f"modules.base.calibration={path}", "modules.base.timeout=0.5",
                 "operator.scripted.base_side=0.3", "operator.scripted.base_speed=0.2",
                 "modules.base.scripted.stand=0.3", *RIG]
    cfg = compose(overrides)
    spec = scripted_phone.build_spec(cfg, load_geometry(cfg.modules.base).geometry, "", "", "", "walk")
    walk = scripted_phone.make_walk(spec)
    fourth_side = [i for i, seg in enumerate(walk.segments) if seg.kind == "walk"][3]
    last_side_done = float(walk.starts[fourth_side + 1])  # the fourth side ends here (then a last turn)

    # A trial in which the bridge, whose loop does nothing but tick, ran below half its rate
    # (33.7 Hz of 500 once, in a fresh-clone run on a host busy with other work) says nothing
    # about the base module: its poses then go stale and every stale hold re-references, by
    # design. Such a trial is void and is run again, twice at most; it is never judged.
    nominal_hz = float(cfg.robot.bridge.rate_hz)
    for trial in range(3):
        run = walk_the_square(overrides, port, last_side_done)
        assert run["returncode"] == 0, run["out"]
        if not run["bridge_hz"] < STARVED * nominal_hz:
            break
        print(f"\ntrial {trial + 1}: the bridge ran at {run['bridge_hz']:.1f} Hz of {nominal_hz:.0f} "
              "(the host starved it): a void trial, run again")
    else:
        pytest.skip(f"the host starved the bridge in 3 trials of 3 (last {run['bridge_hz']:.1f} Hz of "
                    f"{nominal_hz:.0f} Hz): nothing was measured")
    out, poses, teleop, driving = run["out"], run["poses"], run["teleop"], run["driving"]
    assert "stopped: Ctrl-C" in out and "FAILED" not in out

    path_xy = np.array([p[:2] for t, p in poses if t >= driving])
    start = next(p for t, p in poses if t >= driving)
    square = walks.square_corners(start, spec["side"])
    error = walks.distance_to_polyline(path_xy, square)
    during = [(s, r, a) for t, s, r, a in teleop if t >= driving]
    diagnosis = (f"references {max(r for _, r, _ in during)}, states {sorted({s for s, _, _ in during})}, "
                 f"max pose age {max(a for _, _, a in during):.3f} s, bridge Hz {run['bridge_hz']:.1f}")
    print(f"\nteleop: base path vs operator square: max {error.max() * 1000:.2f} mm, "
          f"mean {error.mean() * 1000:.2f} mm over {len(error)} poses; {diagnosis}")
    assert error.max() < 0.02, f"base path off the operator's square by {error.max() * 100:.1f} cm; {diagnosis}"
    # It really went round: every corner was reached (within 2 cm).
    for corner in square[1:4]:
        assert np.min(np.linalg.norm(path_xy - corner, axis=1)) < 0.02, corner
    assert np.linalg.norm(path_xy[-1] - square[0]) < 0.02
    assert max(r for _, r, _ in during) == 1  # one reference for the whole walk: no hold on the way
