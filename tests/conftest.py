"""Shared fixtures: a temporary home for every test, composed configs, a free loopback port for
bus tests, a wait on a condition, and a probe that samples the streams of a running
`modpack teleop`."""

from __future__ import annotations

import itertools
import os
import socket
import subprocess
import sys
import time

import pytest

from modpack.config import compose
from modpack.runtime.ports import free_tcp_port

# Set under the temporary home, so that nothing a test runs (in this process or in a child,
# which inherits the environment) reads or writes the user's ~/.config, ~/.modpack, caches...
XDG_DIRS = {"XDG_CONFIG_HOME": ".config", "XDG_DATA_HOME": ".local/share", "XDG_STATE_HOME": ".local/state",
            "XDG_CACHE_HOME": ".cache"}


def _point_home_at(mp: pytest.MonkeyPatch, home) -> None:
    mp.setenv("HOME", str(home))
    for var, sub in XDG_DIRS.items():
        mp.setenv(var, str(home / sub))


def pytest_collection_modifyitems(items):
    """Files that hold slow tests run first (the order within each group is kept). `make test`
    runs two workers that take whole files (`-n 2 --dist loadfile`): with the long files first,
    the short ones share out at the end, rather than one worker finishing a long file alone."""
    slow_files = {item.path for item in items if item.get_closest_marker("slow")}
    items.sort(key=lambda item: item.path not in slow_files)


@pytest.fixture(scope="session", autouse=True)
def session_home(tmp_path_factory):
    """A temporary home for the session's and modules' fixtures (set up before any test's)."""
    with pytest.MonkeyPatch.context() as mp:
        home = tmp_path_factory.mktemp("session-home")
        _point_home_at(mp, home)
        yield home


@pytest.fixture(autouse=True)
def hermetic_home(tmp_path_factory, monkeypatch):
    """Every test gets its own empty HOME and XDG folders (not inside its tmp_path, which tests
    list)."""
    home = tmp_path_factory.mktemp("home")
    _point_home_at(monkeypatch, home)
    return home


PORTS_PER_WORKER = 2000  # loopback ports each pytest-xdist worker hands out, below the kernel's ephemeral range
_ports = None  # this worker's cycle of candidate ports (False: no room below the ephemeral range)


def _worker_ports():
    """This worker's own slice of the ports below the ephemeral range (ip_local_port_range):
    the OS hands those out to nobody, so another worker's outgoing connection or port-0 bind
    cannot take one between the pick and the bind (a fresh-clone run lost a supervisor test
    to 'tcp/127.0.0.1:34849 is taken'). gw0 gets 10000-11999, gw1 12000-13999, and so on."""
    try:
        with open("/proc/sys/net/ipv4/ip_local_port_range") as f:
            ephemeral = int(f.read().split()[0])
    except (OSError, ValueError, IndexError):
        return False
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    index = int(worker[2:]) if worker[2:].isdigit() else 0
    start = 10000 + index * PORTS_PER_WORKER
    if start + PORTS_PER_WORKER > ephemeral:
        return False
    return itertools.cycle(range(start, start + PORTS_PER_WORKER))


def free_port() -> int:
    """A loopback TCP port nothing is bound to, from this worker's own slice (the OS's pick
    where the slice does not fit below the ephemeral range)."""
    global _ports
    if _ports is None:
        _ports = _worker_ports()
    if _ports is not False:
        for _ in range(PORTS_PER_WORKER):
            port = next(_ports)
            with socket.socket() as s:
                try:
                    s.bind(("127.0.0.1", port))
                except OSError:
                    continue
            return port
    return free_tcp_port()


def wait_for(predicate, timeout: float = 60.0, interval: float = 0.05) -> bool:
    """Poll `predicate` until it is true (returns True) or `timeout` s have passed (False): a
    wait on the condition itself, with a deadline generous enough for a loaded machine."""
    deadline = time.monotonic() + timeout
    while True:
        if predicate():
            return True
        if time.monotonic() >= deadline:
            return False
        time.sleep(interval)


def tcp_listening(port: int) -> bool:
    """Whether a socket on this machine listens on TCP `port` (Linux's /proc/net/tcp and tcp6;
    looking there, unlike a test connection, disturbs nothing)."""
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            with open(table) as f:
                rows = f.read().splitlines()[1:]
        except OSError:
            continue
        for row in rows:
            local, state = row.split()[1], row.split()[3]
            if state == "0A" and int(local.rsplit(":", 1)[1], 16) == port:  # 0A: LISTEN
                return True
    return False


def wait_for_stream(robot: str, port: int, stream: str, msg_type, timeout: float = 90.0) -> bool:
    """Whether a message on `stream` arrives, within `timeout` s, from the bus whose process
    listens on 127.0.0.1:<port> (a probe session, closed again). A process publishing is one
    that is up and running, so this replaces a fixed sleep before talking to it."""
    from modpack.bus import Bus, BusSettings

    deadline = time.monotonic() + timeout
    if not wait_for(lambda: tcp_listening(port), timeout):
        return False
    settings = BusSettings(robot=robot, listen=["tcp/127.0.0.1:0"], connect=[f"tcp/127.0.0.1:{port}"])
    with Bus(settings, "probe") as bus:
        sub = bus.subscribe(stream, msg_type)
        return wait_for(lambda: sub.latest is not None, max(deadline - time.monotonic(), 0.0))


@pytest.fixture
def port() -> int:
    return free_port()


@pytest.fixture(params=["arx5", "rby1m"])
def robot_cfg(request):
    return compose([f"robot={request.param}"])


def sample_teleop(robot: str, port: int, args: list[str], streams: dict, timeout: float = 90.0):
    """Run `modpack teleop robot=<robot> ... bus.listen=[tcp/127.0.0.1:<port>] <args>` and, while
    it runs, take the latest message of every stream in `streams` ({name: (stream, type)})
    every 50 ms once all of them have one. Returns (proc, {name: [message, ...]}, stdout, stderr)."""
    from modpack.bus import Bus, BusSettings

    proc = subprocess.Popen(
        [sys.executable, "-m", "modpack.cli.main", "teleop", f"robot={robot}", "dashboard=false",
         f"bus.listen=[tcp/127.0.0.1:{port}]", *args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    samples = {name: [] for name in streams}
    try:
        # the probe connects once the run listens (a session retries a refused connect, but
        # only after a back-off of seconds)
        wait_for(lambda: tcp_listening(port) or proc.poll() is not None, timeout)
        settings = BusSettings(robot=robot, listen=["tcp/127.0.0.1:0"], connect=[f"tcp/127.0.0.1:{port}"])
        with Bus(settings, "probe") as bus:
            subs = {name: bus.subscribe(stream, msg_type) for name, (stream, msg_type) in streams.items()}
            deadline = time.monotonic() + timeout
            while proc.poll() is None and time.monotonic() < deadline:
                latest = {name: sub.latest for name, sub in subs.items()}
                if all(m is not None for m in latest.values()):
                    for name, msg in latest.items():
                        samples[name].append(msg)
                time.sleep(0.05)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    return proc, samples, out, err


class FakeSubscription:
    """A subscription a test sets by hand (`latest`), for a module run in the test's process."""

    def __init__(self):
        self.latest = None

    def age(self, now):
        return None


class FakeBus:
    """The bus of a module run in the test's process: what it puts, by stream (`put`), and the
    subscriptions it asks for (`subs`, one per stream, settable)."""

    def __init__(self):
        self.put: dict[str, list] = {}
        self.subs: dict[str, FakeSubscription] = {}

    def subscribe(self, stream, msg_type, callback=None, out_of_order=False):
        return self.subs.setdefault(stream, FakeSubscription())

    def publisher(self, stream, msg_type):
        sent = self.put.setdefault(stream, [])

        class Publisher:
            def put(self, msg):
                sent.append(msg)

        return Publisher()


def read_pty(fd: int, into: bytearray) -> None:
    """Append what a pseudo-terminal's master has ready now to `into` (no wait)."""
    import os
    import select

    while select.select([fd], [], [], 0)[0]:
        try:
            chunk = os.read(fd, 65536)
        except OSError:
            return
        if not chunk:
            return
        into.extend(chunk)
