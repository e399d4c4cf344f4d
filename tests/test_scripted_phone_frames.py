"""The scripted phone sends one pose an XR frame, on the frame grid, as a WebXR session does.

Found under `make test-loaded` (issue 16): the phone's loop, late after a stall, sent its next
poses a millisecond or two apart, each stamped with when it went; with the rig's 2 mm tracking
noise between them that reads as a walk at over 2 m/s, and the base module held the base for
a tracking jump it had not seen (the base-square test failed by 8.8 cm)."""

from __future__ import annotations

import asyncio
import json
import os
import time

import numpy as np

from modpack.config import compose
from modpack.modules.base import scripted_phone
from modpack.modules.base.calibration import load_geometry


def _phone(**overrides) -> scripted_phone.ScriptedPhone:
    cfg = compose(["robot=arx5", "modules=[base]", "operator=scripted", "modules.base.scripted.noise=0.002",
                   *[f"{k}={v}" for k, v in overrides.items()]])
    spec = scripted_phone.build_spec(cfg, load_geometry(cfg.modules.base).geometry, "", "", "", "walk")
    return scripted_phone.ScriptedPhone(spec)


def test_the_frame_due_is_the_newest_on_the_grid_and_a_late_loop_drops_the_ones_it_missed():
    phone = _phone()
    p, t0 = phone.period, phone.t0
    assert phone.frame_due(t0 + 2.5 * p, None) == 2
    assert phone.frame_due(t0 + 2.9 * p, 2) is None  # sent already: wait for the next
    assert phone.frame_due(t0 + 7.1 * p, 2) == 7  # 3 to 6 missed: dropped, not sent late
    assert phone.frame_time(7) == t0 + 7 * p


class _StallingSocket:
    """A socket whose send stalls its caller now and then, as a loaded host does."""

    def __init__(self, seconds: float):
        self.sent: list[dict] = []
        self.until = time.monotonic() + seconds

    async def send(self, text: str) -> None:
        self.sent.append(json.loads(text))
        if len(self.sent) % 4 == 0:
            time.sleep(0.023)  # the whole loop stalls 23 ms (1.4 frames at 60 Hz)
        if time.monotonic() > self.until:
            raise EOFError


def test_a_stalled_loop_never_sends_two_poses_closer_than_a_frame_apart():
    phone = _phone()
    phone.parent = os.getppid()  # the phone's own check that whoever started it still runs
    ws = _StallingSocket(0.6)
    try:
        asyncio.run(phone._send(ws))
    except EOFError:
        pass
    stamps = np.array([m["xr_t"] for m in ws.sent]) / 1e3
    assert len(stamps) > 10
    frames = np.diff(stamps) / phone.period
    assert np.all(frames > 0.999), frames.min()  # at least one frame apart (the old loop: 0.1 of one)
    assert np.allclose(frames, np.round(frames), atol=1e-6)  # on the grid
    assert np.all(np.diff([m["seq"] for m in ws.sent]) == 1)
