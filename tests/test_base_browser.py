"""The phone page in a real browser: Debian's headless Chromium driven by Playwright, loading
the page over HTTPS from the project's own server. Headless Chromium has no XR device, so the
test injects a fake XR pose source (navigator.xr whose session's requestAnimationFrame yields
viewer poses of a scripted walk at 60 Hz); the page itself is the production page."""

from __future__ import annotations

import os
import shutil
import time

import numpy as np
import pytest

from modpack.modules.base import tracker as tracking
from modpack.modules.base.certs import ensure_certificate
from modpack.modules.base.frames import PhoneGeometry
from modpack.modules.base.pairing import Pairing
from modpack.modules.base.protocol import PoseInbox
from modpack.modules.base.server import PhoneServer

CHROMIUM = "/usr/bin/chromium"
pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not (os.path.exists(CHROMIUM) and shutil.which(CHROMIUM)),
                       reason=f"Debian's chromium is not installed at {CHROMIUM} (apt-get install chromium; "
                              "`make test` does it as root)"),
]
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        "--ignore-certificate-errors"]
TOKEN = "pairc0de42"

# The fake XR device: an immersive-ar session whose frames come at 60 Hz on a deadline
# schedule (a frame late because this shared machine starved the browser is delivered as soon
# as it can be, up to 0.5 s behind, so the source keeps 60 Hz on average; what the test
# measures is whether the page passes every frame on), with the viewer pose of a phone carried
# forward (-z in WebXR) at 0.25 m/s while yawing gently.
FAKE_XR = r"""
(() => {
  const RATE = 60;
  function viewerPose(t) {
    const yaw = 0.3 * Math.sin(0.5 * t);
    return {
      position: { x: 0.02 * Math.sin(t), y: 0.0, z: -0.25 * t, w: 1 },
      orientation: { x: 0, y: Math.sin(yaw / 2), z: 0, w: Math.cos(yaw / 2) },
    };
  }
  class FakeXRSession extends EventTarget {
    constructor(options) {
      super();
      this.options = options;
      this.renderState = {};
      this.inputSources = [];
      this.visibilityState = 'visible';
      this._callbacks = new Map();
      this._id = 0;
      this._ended = false;
      this._t0 = performance.now();
      this._due = this._t0;
      setTimeout(() => this._tick(), 0);
    }
    updateRenderState(state) { Object.assign(this.renderState, state); }
    requestReferenceSpace(type) { return Promise.resolve({ type }); }
    requestAnimationFrame(cb) { const id = ++this._id; this._callbacks.set(id, cb); return id; }
    cancelAnimationFrame(id) { this._callbacks.delete(id); }
    end() { this._ended = true; this.dispatchEvent(new Event('end')); return Promise.resolve(); }
    _tick() {
      if (this._ended) return;
      const now = performance.now();
      const pose = viewerPose((now - this._t0) / 1000);
      const frame = { session: this, getViewerPose: () => ({ transform: pose, emulatedPosition: false, views: [] }) };
      const callbacks = [...this._callbacks.values()];
      this._callbacks.clear();
      window.__fakeXR.frames += 1;
      for (const cb of callbacks) { try { cb(now, frame); } catch (e) { console.error(e); } }
      this._due += 1000 / RATE;
      if (this._due < performance.now() - 500) this._due = performance.now();
      setTimeout(() => this._tick(), Math.max(0, this._due - performance.now()));
    }
  }
  const xr = {
    isSessionSupported: (mode) => Promise.resolve(mode === 'immersive-ar'),
    requestSession: (mode, options) => {
      if (mode !== 'immersive-ar') return Promise.reject(new Error('only immersive-ar'));
      const session = new FakeXRSession(options);
      window.__fakeXR.session = session;
      return Promise.resolve(session);
    },
  };
  window.__fakeXR = { frames: 0, session: null };
  Object.defineProperty(Navigator.prototype, 'xr', { get: () => xr, configurable: true });
  Object.defineProperty(window, 'XRWebGLLayer', {
    value: class XRWebGLLayer { constructor(session, gl) { this.framebuffer = null; } }, configurable: true, writable: true,
  });
})();
"""


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        # launch() gives every run a fresh temporary profile (user-data dir); no download.
        b = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
        yield b
        b.close()


class Served:
    def __init__(self, state_dir, port):
        self.state_dir, self.port = state_dir, port
        self.cert = ensure_certificate(state_dir, ["127.0.0.1"])
        self.samples = []
        self.inbox = PoseInbox(sink=self.samples.append)
        self.server = None

    def start(self, token=TOKEN):
        self.server = PhoneServer("127.0.0.1", self.port, self.cert, Pairing(self.state_dir / "pairing.json", token),
                                  self.inbox, ping_interval=1.0)
        self.server.start()
        return self.server

    def stop(self):
        self.server.stop()


def _page(browser, served: Served, token: str):
    context = browser.new_context(ignore_https_errors=True)
    context.add_init_script(FAKE_XR)
    page = context.new_page()
    page.goto(f"https://127.0.0.1:{served.port}/#pair={token}")
    return context, page


def _wait(predicate, timeout=10.0, what="condition"):
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.02)


def _phone(page) -> dict:
    return page.evaluate("() => ({...window.modpackPhone})")


def test_page_streams_poses_deadman_refusals_and_reconnects(browser, tmp_path, port):
    served = Served(tmp_path, port)
    server = served.start()
    ctx1, page = _page(browser, served, TOKEN)
    try:
        page.wait_for_function("() => window.modpackPhone && window.modpackPhone.conn === 'paired'", timeout=10000)
        assert page.locator("#conn").inner_text() == "connected"
        page.click("#start")
        page.wait_for_function("() => window.modpackPhone.xr === 'running'", timeout=5000)
        assert page.evaluate("() => window.__fakeXR.session.options.requiredFeatures") == ["local"]

        # -- poses flow, with sequence numbers and timestamps. Their rate is only checked to be
        # within an order of magnitude of the source's 60 Hz: what a starved browser on a
        # loaded machine reaches is no property of the page.
        _wait(lambda: served.inbox.count > 30, what="first poses")
        t0, count = time.monotonic(), served.inbox.count
        _wait(lambda: served.inbox.count > count + 120, timeout=30, what="two seconds of poses")
        rate = served.inbox.rate_between(t0, time.monotonic())
        print(f"\nbrowser: server received {rate:.1f} poses/s")
        assert rate > 6.0, f"server received {rate:.1f} poses/s"
        seqs = [s.seq for s in served.samples]
        assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
        assert all(s.phone_time > 0 and s.xr_time > 0 for s in served.samples[-10:])
        assert float(page.locator("#rate").inner_text()) > 6
        page.wait_for_function("() => window.modpackPhone.rtt !== null", timeout=5000)
        assert page.locator("#rtt").inner_text() != "-"

        # -- deadman: drive only while the thumb is down
        assert not served.inbox.latest.drive
        box = page.locator("#deadman").bounding_box()
        cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
        marks = {}
        for name, press in (("hold1", True), ("release", False), ("hold2", True), ("end", False)):
            if press:
                page.mouse.move(cx, cy)
                page.mouse.down()
            else:
                page.mouse.up()
            _wait(lambda: served.inbox.latest.drive == press, timeout=3, what=f"drive={press}")
            marks[name] = len(served.samples)
            if name == "hold1":
                server.set_robot_status("driving", "driving")
                page.wait_for_function("() => document.getElementById('deadman-label').textContent === 'DRIVING'",
                                       timeout=3000)
            time.sleep(0.6)
        assert page.locator("#deadman-label").inner_text() == "HOLD TO DRIVE"
        # Replayed through the module's tracker with a perfect follower: the target moves only
        # while held, and resuming re-references instead of jumping to where the phone went.
        tr = tracking.OperatorTracker(PhoneGeometry.make([-0.004, 0.019, -0.055], [0, 0, 0], [0.0, 0.0, 0.0]), 0.5)
        base, targets, drives = np.zeros(3), [], []
        for s in served.samples[marks["hold1"] - 5:marks["end"]]:
            out = tr.update(s.arrival, s, base)
            base = out.target
            targets.append(base.copy())
            drives.append(s.drive)
        targets, drives = np.array(targets), np.array(drives)
        step = np.linalg.norm(np.diff(targets[:, :2], axis=0), axis=1)
        assert step.max() < 0.25 * 0.1  # never more than 0.1 s of walking in one frame: no jump
        runs = np.split(np.arange(len(drives)), np.flatnonzero(np.diff(drives)) + 1)
        assert [bool(drives[r[0]]) for r in runs] == [False, True, False, True, False]
        for r in runs:
            spread = np.ptp(targets[r, 0])
            assert spread > 0.1 if drives[r[0]] else spread < 1e-12  # moved while held, still while released
        assert tr.references >= 2

        # -- a wrong code is refused, with the reason on the page
        ctx2, wrong = _page(browser, served, "wrongcode1")
        wrong.wait_for_function("() => window.modpackPhone.conn === 'refused'", timeout=10000)
        assert "wrong pairing code" in wrong.locator("#message").inner_text()
        # -- a second phone with the right code: already paired
        ctx3, second = _page(browser, served, TOKEN)
        second.wait_for_function("() => window.modpackPhone.conn === 'refused'", timeout=10000)
        assert "already paired" in second.locator("#message").inner_text()
        assert server.connections == 1 and server.refusals >= 2
        ctx2.close()
        ctx3.close()

        # -- the backpack restarts: the page reconnects by itself and the poses flow again
        server.stop()
        page.wait_for_function("() => window.modpackPhone.conn === 'reconnecting'", timeout=10000)
        assert "reconnecting" in page.locator("#message").inner_text()
        count = served.inbox.count
        time.sleep(0.5)
        restarted = served.start(token="n3wc0de999")  # a new code; the page pairs by its session
        page.wait_for_function("() => window.modpackPhone.conn === 'paired' && window.modpackPhone.connects >= 2",
                               timeout=15000)
        _wait(lambda: served.inbox.count > count + 60, what="poses after the restart")
        assert restarted.connections == 1
        assert _phone(page)["xr"] == "running"
    finally:
        ctx1.close()
        served.stop()
