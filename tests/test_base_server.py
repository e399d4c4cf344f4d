"""The phone page server over real HTTPS and websockets: certificate, pairing, one phone at a
time, reconnect across a restart."""

from __future__ import annotations

import json
import ssl
import time
import urllib.error
import urllib.request

import pytest
from cryptography import x509
from websockets.exceptions import InvalidStatus

from modpack.modules.base.certs import certificate_addresses, ensure_certificate, machine_addresses
from modpack.modules.base.pairing import Pairing
from modpack.modules.base.phone_link import PhoneLink
from modpack.modules.base.protocol import PoseInbox
from modpack.modules.base.server import PhoneServer

TOKEN = "k3j9qx2m4p"


def pose(seq: int, drive: bool = False) -> str:
    return json.dumps({"type": "pose", "seq": seq, "t": 1.0 * seq, "xr_t": 0.0, "p": [0.0, 0.0, -0.01 * seq],
                       "q": [0, 0, 0, 1], "drive": drive})


@pytest.fixture
def served(tmp_path, port):
    cert = ensure_certificate(tmp_path, ["127.0.0.1"])
    inbox = PoseInbox()
    server = PhoneServer("127.0.0.1", port, cert, Pairing(tmp_path / "pairing.json", TOKEN), inbox, ping_interval=1.0)
    server.start()
    ctx = ssl.create_default_context(cafile=str(cert.certfile))  # real verification against the SAN
    yield server, inbox, ctx, tmp_path
    server.stop()


def _ws(server, ctx, **query):
    q = "&".join(f"{k}={v}" for k, v in query.items())
    # a loaded host can hold the server thread's TLS handshake for seconds (a fresh-clone run timed out at 5)
    return PhoneLink(f"wss://127.0.0.1:{server.port}/ws?{q}", ctx, open_timeout=30)


def _wait(predicate, timeout=5.0):
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError("condition not reached")
        time.sleep(0.01)


def test_certificate_covers_the_machine_and_is_what_ios_accepts(tmp_path):
    addresses = machine_addresses("0.0.0.0")
    assert "127.0.0.1" in addresses
    paths = ensure_certificate(tmp_path, addresses)
    cert = x509.load_pem_x509_certificate(paths.certfile.read_bytes())
    assert set(addresses) <= set(certificate_addresses(paths.certfile))
    assert (cert.not_valid_after_utc - cert.not_valid_before_utc).days <= 825
    assert cert.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    assert (paths.keyfile.stat().st_mode & 0o077) == 0  # the key is the owner's only
    # Kept while it covers the addresses; regenerated for a new one.
    before = paths.certfile.read_bytes()
    assert ensure_certificate(tmp_path, addresses).certfile.read_bytes() == before
    ensure_certificate(tmp_path, addresses + ["10.9.8.7"])
    assert "10.9.8.7" in certificate_addresses(paths.certfile)


def test_page_cert_and_pair_api_over_https(served):
    server, inbox, ctx, _ = served
    base = f"https://127.0.0.1:{server.port}"
    page = urllib.request.urlopen(base + "/", context=ctx).read().decode()
    assert "HOLD TO DRIVE" in page and "/static/phone.js" in page
    assert b"requestSession('immersive-ar'" in urllib.request.urlopen(base + "/static/phone.js", context=ctx).read()
    cert = urllib.request.urlopen(base + "/cert", context=ctx)
    assert cert.headers["Content-Type"] == "application/x-x509-ca-cert"
    x509.load_der_x509_certificate(cert.read())
    assert b"Certificate Trust Settings" in urllib.request.urlopen(base + "/trust", context=ctx).read()
    ok = json.loads(urllib.request.urlopen(f"{base}/api/pair?token={TOKEN}", context=ctx).read())
    assert ok == {"ok": True, "reason": "paired"}
    with pytest.raises(urllib.error.HTTPError) as err:
        urllib.request.urlopen(f"{base}/api/pair?token=wrong", context=ctx)
    assert err.value.code == 403 and "wrong pairing code" in json.loads(err.value.read())["reason"]


def test_wrong_token_is_refused_before_the_websocket_opens(served):
    server, inbox, ctx, _ = served
    for query in ({"token": "wrong"}, {}, {"session": "made-up"}):
        with pytest.raises(InvalidStatus) as err:
            _ws(server, ctx, **query)
        assert err.value.response.status_code == 403
    assert server.connections == 0 and server.refusals == 3


def test_pairing_one_phone_at_a_time_and_reconnect_with_the_session(served, port):
    server, inbox, ctx, state = served
    with _ws(server, ctx, token=TOKEN) as phone:
        hello = json.loads(phone.recv(timeout=5))
        assert hello["type"] == "paired" and hello["session"]
        session = hello["session"]
        for i in range(1, 6):
            phone.send(pose(i, drive=i > 2))
        acks = [m for m in (json.loads(phone.recv(timeout=5)) for _ in range(12)) if m["type"] == "ack"]
        assert [a["seq"] for a in acks][:5] == [1, 2, 3, 4, 5]
        assert inbox.latest.seq == 5 and inbox.latest.drive
        # A second phone: the code is right, but one phone is already driving.
        with pytest.raises(InvalidStatus) as err:
            _ws(server, ctx, token=TOKEN)
        assert err.value.response.status_code == 403
        answer = urllib.request.Request(f"https://127.0.0.1:{server.port}/api/pair?token={TOKEN}")
        with pytest.raises(urllib.error.HTTPError) as busy:
            urllib.request.urlopen(answer, context=ctx)
        assert busy.value.code == 409 and "already paired" in json.loads(busy.value.read())["reason"]
        phone.send("not json")
        phone.send(json.dumps({"type": "pose", "seq": 9, "p": [0, 0, float("nan")], "q": [0, 0, 0, 1]}))
        _wait(lambda: inbox.rejected == 2)
    _wait(lambda: not server.connected)
    # The one-time code is spent; the session still works, also after a restart.
    with pytest.raises(InvalidStatus):
        _ws(server, ctx, token=TOKEN)
    server.stop()
    again = PhoneServer("127.0.0.1", port, server.cert, Pairing(state / "pairing.json", "an0therc0d"), inbox)
    again.start()
    try:
        with _ws(again, ctx, session=session) as phone:
            assert json.loads(phone.recv(timeout=5))["type"] == "paired"
            phone.send(pose(1))
            _wait(lambda: inbox.latest.connection != 0 and again.connected)
    finally:
        again.stop()


def test_robot_status_and_prompts_reach_the_phone(served):
    server, inbox, ctx, _ = served
    with _ws(server, ctx, token=TOKEN) as phone:
        assert json.loads(phone.recv(timeout=5))["robot"]["state"] == "waiting"
        server.set_robot_status("driving", "driving")
        server.prompt("Turn in place", 0.25)
        seen = set()
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and not {"robot", "prompt"} <= seen:
            msg = json.loads(phone.recv(timeout=5))
            if msg["type"] == "robot" and msg["state"] == "driving":
                seen.add("robot")
            if msg["type"] == "prompt" and msg["progress"] == 0.25:
                seen.add("prompt")
        assert seen == {"robot", "prompt"}


def test_a_busy_port_is_one_line(served, tmp_path):
    server, inbox, ctx, _ = served
    from modpack.modules.base.server import ServerError

    other = PhoneServer("127.0.0.1", server.port, server.cert, Pairing(None), PoseInbox())
    with pytest.raises(ServerError, match=f"cannot serve the phone page on 127.0.0.1:{server.port}"):
        other.start()


def test_the_test_phone_does_all_its_tls_on_one_thread(served, monkeypatch):
    """The phone link (the bench's and these tests' client) reads on one thread while the caller
    writes on another; its TLS must still be one thread's: two threads in one OpenSSL
    connection (websockets' sync client) lost one upgrade request in 150 to 300 on a loaded host."""
    import threading

    server, inbox, ctx, _ = served
    touched: set[str] = set()

    def recording(cls, name):
        original = getattr(cls, name)

        def call(self, *args, **kwargs):
            touched.add(threading.current_thread().name)
            return original(self, *args, **kwargs)
        monkeypatch.setattr(cls, name, call)

    for cls, names in ((ssl.SSLObject, ("read", "write", "do_handshake")),
                       (ssl.SSLSocket, ("read", "write", "recv", "recv_into", "send", "sendall", "do_handshake"))):
        for name in names:
            recording(cls, name)
    with _ws(server, ctx, token=TOKEN) as phone:
        got: list = []
        reader = threading.Thread(target=lambda: got.extend(json.loads(m)["type"] for m in phone), name="reader")
        reader.start()
        for i in range(1, 21):
            phone.send(pose(i, drive=True))
        _wait(lambda: inbox.latest is not None and inbox.latest.seq == 20)
    reader.join(10)
    assert "ack" in got and not reader.is_alive()  # its iteration ended with the close
    from websockets.exceptions import ConnectionClosed
    with pytest.raises(ConnectionClosed):
        phone.recv(timeout=1)  # after the close: at once, never a wait on a loop that is gone
    assert touched - {"phone-server"} == {"phone-link"}, touched
