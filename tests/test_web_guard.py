"""Hostile clients against every vfkit web endpoint (vfkit.web, docs/security.md): the study
page and its API, the input process's WebSocket, viser's page and socket (the study's 3D
views and the demo's), each x {a foreign Origin, a wrong Host, no token, a wrong token}
refused while the page's own requests are served; a second tab cannot write; no control
changes the condition during a trial; a closed tab's trial is not kept."""

from __future__ import annotations

import base64
import json
import random
import socket
import string
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from vfkit.web import Guard, new_token, tokens_equal
from vfkit.web.guard import check_bind, is_loopback, split_token_path

ATTACKS = ("foreign origin", "wrong host", "no token", "wrong token")
PROTOCOL = """
[study]
conditions = ["A1", "A3"]
trials_per_condition = 1
practice_trials = 1
practice_condition = "A3"
trial_timeout_s = 30
consent = "I agree."
instructions = "Two loops."
open_question = "What was hard?"
"""


def _wrong_token(rng: random.Random, token: str) -> str:
    """A token of the same length and alphabet, differing in at least one place."""
    alphabet = string.ascii_letters + string.digits + "-_"
    while True:
        t = list(token)
        for _ in range(rng.randint(1, 3)):
            t[rng.randrange(len(t))] = rng.choice(alphabet)
        if "".join(t) != token:
            return "".join(t)


def _raw(port: int, target: str, headers: dict[str, str], *, method: str = "GET", body: bytes = b"",
         ws: bool = False, timeout_s: float = 10.0) -> tuple[int, bytes]:
    """One HTTP request (a WebSocket handshake with ``ws``) with exactly these headers: the
    status code and what followed the status line."""
    lines = [f"{method} {target} HTTP/1.1"] + [f"{k}: {v}" for k, v in headers.items()]
    if ws:
        key = base64.b64encode(random.Random(port).randbytes(16)).decode()
        lines += ["Upgrade: websocket", "Connection: Upgrade", f"Sec-WebSocket-Key: {key}",
                  "Sec-WebSocket-Version: 13"]
    else:
        lines.append("Connection: close")
    if body:
        lines.append(f"Content-Length: {len(body)}")
    with socket.create_connection(("127.0.0.1", port), timeout=timeout_s) as s:
        s.sendall(("\r\n".join(lines) + "\r\n\r\n").encode() + body)
        data = b""
        while b"\r\n\r\n" not in data or (not ws and len(data) < 64):
            chunk = s.recv(65536)
            if not chunk:
                break
            data += chunk
            if ws and b"\r\n\r\n" in data:
                break
    status = int(data.split(b" ", 2)[1])
    return status, data


def _attack(kind: str, *, host: str, origin: str | None, token: str, rng: random.Random
            ) -> tuple[dict[str, str], str | None]:
    """The headers (Host, Origin) and token of one attack on a request the page makes with
    ``host``, ``origin`` and ``token``."""
    h: dict[str, str] = {"Host": host}
    if origin is not None:
        h["Origin"] = origin
    tok: str | None = token
    if kind == "foreign origin":
        h["Origin"] = rng.choice(["http://evil.example", "http://127.0.0.1.evil.example:8080", "null",
                                  f"http://localhost:{rng.randint(1, 65535)}", "https://" + host])
    elif kind == "wrong host":
        h["Host"] = rng.choice(["evil.example", "evil.example:" + host.rsplit(":", 1)[1],
                                "127.0.0.1.nip.io:" + host.rsplit(":", 1)[1], "localhost:1"])
    elif kind == "no token":
        tok = None
    elif kind == "wrong token":
        tok = _wrong_token(rng, token)
    return h, tok


# ---------------------------------------------------------------------------------------
# the guard itself
# ---------------------------------------------------------------------------------------
def test_the_guard_on_random_requests():
    rng = random.Random(31)
    tok = new_token()
    g = Guard(token=tok, origin_ports=(8080,))
    assert g.refuse(host="127.0.0.1:9000", origin="http://localhost:8080", token=tok, port=9000) is None
    assert g.refuse(host="localhost:9000", origin=None, token=tok, port=9000) is None
    for _ in range(300):
        host = rng.choice(["127.0.0.1:9000", "localhost:9000", "LOCALHOST:9000", "evil:9000", "", None,
                           "127.0.0.1:9001", "127.0.0.1", "127.0.0.1:9000 ", "127.0.0.1:9000\r\nX: y"])
        origin = rng.choice([None, "http://127.0.0.1:8080", "http://localhost:8080", "http://evil", "null",
                             "http://127.0.0.1:9000", "https://127.0.0.1:8080", "http://127.0.0.1:8080/x"])
        token = rng.choice([tok, None, "", tok[:-1], tok + "x", _wrong_token(rng, tok), tok.upper()])
        ok_host = host is not None and host.strip().lower() in ("127.0.0.1:9000", "localhost:9000")
        ok_origin = origin in (None, "http://127.0.0.1:8080", "http://localhost:8080")
        served = g.refuse(host=host, origin=origin, token=token, port=9000) is None
        assert served == (ok_host and ok_origin and token == tok), (host, origin, token)
    assert not tokens_equal(None, tok) and not tokens_equal("\ud800", tok)
    assert split_token_path(f"/t/{tok}/index.html") == (tok, "/index.html")
    assert split_token_path(f"/t/{tok}") == (tok, "/")
    assert split_token_path("/index.html") == (None, "/index.html")


def test_binding_beyond_loopback_needs_the_flag():
    from vfkit.errors import ConfigError

    for h in ("127.0.0.1", "127.0.0.2", "localhost", "::1", "[::1]"):
        assert is_loopback(h)
        check_bind(h, allow_remote=False)
    for h in ("0.0.0.0", "::", "192.168.1.10", "example.org"):
        assert not is_loopback(h)
        with pytest.raises(ConfigError, match="--allow-remote"):
            check_bind(h, allow_remote=False)
        check_bind(h, allow_remote=True)


# ---------------------------------------------------------------------------------------
# the live study's servers (one for the module: its control process takes seconds to start)
# ---------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def study(tmp_path_factory):
    from vfkit.userstudy.live import StudyServer
    from vfkit.userstudy.protocol import load_protocol

    d = tmp_path_factory.mktemp("study")
    (d / "p.toml").write_text(PROTOCOL)
    srv = StudyServer(d / "out", "P01", load_protocol(d / "p.toml"), port=0)
    srv.start()
    try:
        yield srv
    finally:
        srv.stop()


def _study_requests(srv: Any) -> dict[str, dict[str, Any]]:
    """Each endpoint's own request as the page makes it."""
    sp, vp, ip, tok = srv.port, srv.demo.port, srv.input_port, srv.token
    page_origin = f"http://127.0.0.1:{sp}"
    return {
        "study page": dict(port=sp, target="/?token={t}", host=f"127.0.0.1:{sp}", origin=None, ok=200),
        "study state": dict(port=sp, target="/api/state", host=f"127.0.0.1:{sp}", origin=None, hdr=True, ok=200),
        "study hello": dict(port=sp, target="/api/hello", host=f"127.0.0.1:{sp}", origin=page_origin, hdr=True,
                            method="POST", body=b'{"tab": "probe"}', ok=200),
        "input socket": dict(port=ip, target="/?token={t}&lease=x", host=f"127.0.0.1:{ip}", origin=page_origin,
                             ws=True, ok=101),
        "viser page": dict(port=vp, target="/t/{t}/", host=f"localhost:{vp}", origin=None, ok=200),
        "viser socket": dict(port=vp, target="/t/{t}", host=f"localhost:{vp}", origin=f"http://localhost:{vp}",
                             ws=True, ok=101, proto="viser-v"),
    } | {"_token": tok}  # type: ignore[operator]


def _send(req: dict[str, Any], headers: dict[str, str], token: str | None) -> int:
    target = req["target"]
    h = dict(headers)
    if req.get("hdr"):
        target = target.format(t="")
        if token is not None:
            h["X-Vfkit-Token"] = token
        if req.get("body"):
            h["Content-Type"] = "application/json"
    elif token is None:
        target = target.replace("?token={t}&", "?").replace("?token={t}", "").replace("/t/{t}", "")
    else:
        target = target.format(t=token)
    if req.get("proto"):
        import viser

        h["Sec-WebSocket-Protocol"] = f"viser-v{viser.__version__}"
    status, _ = _raw(req["port"], target, h, method=req.get("method", "GET"), body=req.get("body", b""),
                     ws=bool(req.get("ws")))
    return status


ENDPOINTS = ("study page", "study state", "study hello", "input socket", "viser page", "viser socket")


@pytest.mark.parametrize("endpoint", ENDPOINTS)
def test_every_study_endpoint_refuses_each_attack_and_serves_its_page(study, endpoint):
    rng = random.Random(hash(endpoint) % 1000)
    reqs = _study_requests(study)
    tok, req = reqs["_token"], reqs[endpoint]
    own = {"Host": req["host"]} | ({"Origin": req["origin"]} if req["origin"] else {})
    assert _send(req, own, tok) == req["ok"], f"{endpoint}: the page's own request was refused"
    if req["origin"] is None:  # a browser's same-origin GET has none; with one it is served too
        assert _send(req, own | {"Origin": f"http://{req['host']}"}, tok) == req["ok"]
    for kind in ATTACKS:
        for _ in range(3):
            headers, token = _attack(kind, host=req["host"], origin=req["origin"], token=tok, rng=rng)
            status = _send(req, headers, token)
            assert status in (403, 404) and status != req["ok"], (endpoint, kind, headers, status)
            if kind != "no token" or endpoint not in ("viser page", "viser socket"):
                assert status == 403, (endpoint, kind, headers, status)


def test_a_foreign_page_cannot_post_a_simple_request(study):
    """``text/plain`` (what a foreign form or fetch sends without a preflight) is refused even
    with the right token, and so is the page's own request from another Origin."""
    sp, tok = study.port, study.token
    before = study.session.position
    for ctype in ("text/plain", "application/x-www-form-urlencoded", "multipart/form-data; boundary=x"):
        status, _ = _raw(sp, "/api/step", {"Host": f"127.0.0.1:{sp}", "Origin": f"http://127.0.0.1:{sp}",
                                           "X-Vfkit-Token": tok, "Content-Type": ctype},
                         method="POST", body=b'{"index": 0, "result": {"consent": true}}')
        assert status in (400, 409), (ctype, status)
    status, _ = _raw(sp, "/api/step", {"Host": f"127.0.0.1:{sp}", "Origin": "http://evil.example",
                                       "Content-Type": "text/plain"},
                     method="POST", body=b'{"index": 0, "result": {"consent": true}}')
    assert status == 403
    assert study.session.position == before


def test_a_real_websocket_client_of_a_foreign_origin_is_refused(study):
    import viser
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    vp, ip, tok = study.demo.port, study.input_port, study.token
    proto = [f"viser-v{viser.__version__}"]
    for url, sub in ((f"ws://127.0.0.1:{vp}/t/{tok}", proto), (f"ws://127.0.0.1:{ip}/?token={tok}", None)):
        with pytest.raises(InvalidStatus) as e:
            connect(url, origin="http://evil.example", subprotocols=sub, open_timeout=10)  # type: ignore[arg-type]
        assert e.value.response.status_code == 403
    with connect(f"ws://127.0.0.1:{vp}/t/{tok}", origin=f"http://127.0.0.1:{vp}",
                 subprotocols=proto, open_timeout=10) as ws:  # type: ignore[arg-type]
        assert ws.recv(timeout=10)  # viser's scene, served


def _post(srv: Any, path: str, body: dict[str, Any], lease: str = "") -> tuple[int, dict[str, Any]]:
    sp = srv.port
    status, data = _raw(sp, path, {"Host": f"127.0.0.1:{sp}", "Origin": f"http://127.0.0.1:{sp}",
                                   "X-Vfkit-Token": srv.token, "X-Vfkit-Lease": lease,
                                   "Content-Type": "application/json"},
                        method="POST", body=json.dumps(body).encode())
    return status, json.loads(data.split(b"\r\n\r\n", 1)[1] or b"{}")


def _viser_client(server: Any, port: int, token: str) -> Any:
    """A viser page's socket (its own origin, the token), registered as a client (viser does
    so on its first camera message)."""
    import msgspec
    import viser
    import viser._messages as vm
    from websockets.sync.client import connect

    before = set(server.get_clients())  # ids: a client of the previous call may still be leaving
    ws = connect(f"ws://127.0.0.1:{port}/t/{token}", origin=f"http://localhost:{port}",
                 subprotocols=[f"viser-v{viser.__version__}"], open_timeout=10)  # type: ignore[list-item]
    cam = vm.ViewerCameraMessage((1.0, 0.0, 0.0, 0.0), (0.2, 0.2, 0.2), 1.0, 0.01, 10.0, 480, 640,
                                 (0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    ws.send(msgspec.msgpack.encode(cam.as_serializable_dict()))
    deadline = time.time() + 20
    while not set(server.get_clients()) - before and time.time() < deadline:
        time.sleep(0.02)
    assert set(server.get_clients()) - before, "the page's socket was not registered as a client"
    return ws


def _viser_send(srv: Any, message: Any) -> None:
    """One message of a viser page to the study's 3D views."""
    import msgspec

    with _viser_client(srv.demo.server, srv.demo.port, srv.token) as ws:
        ws.send(msgspec.msgpack.encode(message.as_serializable_dict()))
        time.sleep(0.3)


def test_one_writer_and_the_condition_fixed_during_a_trial(study, monkeypatch):
    """The first tab writes; a second is a viewer whose writes (steps, a trial, samples on the
    input socket) are refused with 409 and change nothing; a GUI update of the 3D views'
    hidden Condition control during a trial changes nothing; the writer gone, its trial is
    stopped and not kept."""
    import viser._messages as vm
    from websockets.sync.client import connect

    from vfkit.userstudy import live

    srv = study
    monkeypatch.setattr(live, "LEASE_S", 1.0)
    time.sleep(1.5)  # the lease of the probes above (tab "probe") lapses
    a_status, a = _post(srv, "/api/hello", {"tab": "tab-a"})
    b_status, b = _post(srv, "/api/hello", {"tab": "tab-b"})
    assert (a_status, a["role"], b_status, b["role"]) == (200, "writer", 200, "viewer")
    assert "viewer" in b["error"]
    pos = srv.session.position
    idx = srv.session.current["index"]
    for lease in ("", "x" * len(a["lease"]), a["lease"][:-1]):
        st, ans = _post(srv, "/api/step", {"index": idx, "result": {"consent": True}}, lease)
        assert (st, ans.get("role")) == (409, "viewer")
    assert srv.session.position == pos
    # the writer goes through the consent and instructions, then starts the practice trial
    for result in ({"consent": True}, {}):
        st, ans = _post(srv, "/api/step", {"index": srv.session.current["index"], "result": result}, a["lease"])
        assert st == 200, ans
    trial = srv.session.current
    assert trial["kind"] == "practice"
    st, ans = _post(srv, "/api/trial", {"index": trial["index"]}, "not-the-lease")
    assert st == 409 and srv.running is None
    st, ans = _post(srv, "/api/trial", {"index": trial["index"]}, a["lease"])
    assert st == 200 and srv.running is not None
    # during the trial: a viewer's samples on the input socket are closed, not used
    before = srv.demo._handles_now()[1].copy()
    sample = {"device": "keyboard", "samples": [{"t_ms": time.time() * 1e3 + k, "hands": [
        {"v": [0.0] * 6, "clutch": False}, {"v": [1.0, 1.0, 1.0, 0, 0, 0], "clutch": False}]} for k in range(50)]}
    with connect(f"ws://127.0.0.1:{srv.input_port}/?token={srv.token}&lease=wrong",
                 origin=f"http://127.0.0.1:{srv.port}", open_timeout=10) as ws:
        try:
            for _ in range(5):
                ws.send(json.dumps(sample))
                time.sleep(0.05)
        except Exception:  # noqa: BLE001 - closed by the server: what is asserted below
            pass
    time.sleep(0.3)
    assert np.array_equal(srv.demo._handles_now()[1], before)
    # ... and the Condition control of the 3D views, hidden but there, changes nothing
    preset = srv.demo.preset.name
    other = next(c for c in srv.demo.conditions if c != preset)
    _viser_send(srv, vm.GuiUpdateMessage(srv.demo._cond._impl.uuid, {"value": other}))
    _viser_send(srv, vm.GuiUpdateMessage(srv.demo._reset_button._impl.uuid, {"value": True}))
    from vfkit.viz import control_process as cp

    assert srv.demo.preset.name == preset and srv.demo.writer.refused >= 2
    assert srv.table[cp.IN_PRESET] == srv.demo.conditions.index(preset)  # what the loop runs
    # the writer stops polling (its tab closed): the trial is stopped within the lease, not kept
    deadline = time.time() + 20
    while srv.running is not None and time.time() < deadline:
        time.sleep(0.05)
    assert srv.running is None and "went away" in srv.last_error
    assert srv.session.current["index"] == trial["index"] and srv.saved_trials == 0
    # another tab takes over and sees the same trial again
    st, c = _post(srv, "/api/hello", {"tab": "tab-b"})
    assert (st, c["role"]) == (200, "writer")
    assert srv.session.current["index"] == trial["index"]


# ---------------------------------------------------------------------------------------
# the demo's viser server: the guard and one writer (the first page; then the oldest left)
# ---------------------------------------------------------------------------------------
@pytest.fixture()
def bare_viser():
    from vfkit.web import ViserWriter, start_viser

    tok = new_token()
    server = start_viser(Guard(token=tok), host="127.0.0.1", port=0, verbose=False)
    writer = ViserWriter(server, policy="first")
    dd = server.gui.add_dropdown("Condition", ("A1", "A2", "A3"), initial_value="A3")
    try:
        yield server, writer, dd, tok
    finally:
        server.stop()


def test_the_demo_page_and_socket_refuse_each_attack(bare_viser):
    server, _, _, tok = bare_viser
    port = server.get_port()
    rng = random.Random(7)
    page = dict(port=port, target="/t/{t}/", host=f"127.0.0.1:{port}", origin=None, ok=200)
    sock = dict(port=port, target="/t/{t}", host=f"127.0.0.1:{port}", origin=f"http://127.0.0.1:{port}",
                ws=True, ok=101, proto="viser-v")
    for req in (page, sock):
        own = {"Host": req["host"]} | ({"Origin": req["origin"]} if req["origin"] else {})
        assert _send(req, own, tok) == req["ok"]
        for kind in ATTACKS:
            headers, token = _attack(kind, host=req["host"], origin=req["origin"], token=tok, rng=rng)
            assert _send(req, headers, token) in (403, 404), (req["target"], kind)


def test_the_demo_has_one_writer(bare_viser):
    import msgspec
    import viser._messages as vm

    server, writer, dd, tok = bare_viser
    port = server.get_port()

    def client() -> Any:
        return _viser_client(server, port, tok)

    def choose(ws: Any, value: str) -> None:
        ws.send(msgspec.msgpack.encode(vm.GuiUpdateMessage(dd._impl.uuid, {"value": value}).as_serializable_dict()))
        time.sleep(0.3)

    a, b = client(), client()
    try:
        choose(b, "A1")
        assert dd.value == "A3" and writer.refused == 1  # the second tab views
        choose(a, "A2")
        assert dd.value == "A2"  # the first writes
        a.close()
        deadline = time.time() + 10
        while len(server.get_clients()) > 1 and time.time() < deadline:
            time.sleep(0.02)
        choose(b, "A1")
        assert dd.value == "A1"  # the first gone, the oldest left writes
    finally:
        a.close()
        b.close()


def test_the_study_page_says_where_it_is(study, tmp_path: Path):
    assert study.url.startswith(f"http://127.0.0.1:{study.port}/?token=")
    assert study.demo.url == f"http://127.0.0.1:{study.demo.port}/t/{study.token}/"


# ---------------------------------------------------------------------------------------
# Foxglove (vfkit ros2 run --foxglove): the SDK's server behind the guard
# ---------------------------------------------------------------------------------------
def test_the_foxglove_stream_refuses_each_attack():
    pytest.importorskip("foxglove")
    pytest.importorskip("cryptography")
    from vfkit.presets import get_preset
    from vfkit.ros2.telemetry import Telemetry
    from vfkit.workspace import build_workspace

    logs: list[str] = []
    tel = Telemetry(workspace=build_workspace(), preset=get_preset("A3"), loop_rate_hz=1000.0, foxglove_port=0,
                    log=logs.append)
    tel.start()
    try:
        assert tel.url == f"ws://127.0.0.1:{tel.port}/?token={tel.token}" and tel.token
        assert any(tel.url in line for line in logs)
        rng = random.Random(3)
        req = dict(port=tel.port, target="/?token={t}", host=f"127.0.0.1:{tel.port}", origin=None, ws=True, ok=101)
        fox = {"Sec-WebSocket-Protocol": "foxglove.sdk.v1"}
        for origin in (None, "https://app.foxglove.dev", f"http://localhost:{tel.port}"):
            own = {"Host": req["host"]} | fox | ({"Origin": origin} if origin else {})
            assert _send(req, own, tel.token) == 101, origin
        for kind in ATTACKS:
            for _ in range(3):
                headers, token = _attack(kind, host=req["host"], origin=req["origin"], token=tel.token, rng=rng)
                assert _send(req, headers | fox, token) == 403, (kind, headers)
        # the SDK's own port takes no plain WebSocket (TLS with this run's certificate only)
        inner = int(tel._fox[2].port)
        with pytest.raises((OSError, ValueError, IndexError)):
            status, _ = _raw(inner, "/", {"Host": f"127.0.0.1:{inner}"} | fox, ws=True, timeout_s=5)
            assert status != 101
            raise ValueError(status)
        # the real client through the guard gets the server's hello
        from websockets.sync.client import connect

        with connect(tel.url, subprotocols=["foxglove.sdk.v1"], open_timeout=10) as c:  # type: ignore[list-item]
            assert json.loads(c.recv(timeout=10))["op"] == "serverInfo"
    finally:
        tel.close()
    assert "token" not in json.dumps(tel.summary())


def test_ros2_run_refuses_a_foxglove_host_beyond_loopback_without_allow_remote(capsys):
    """`vfkit ros2 run --foxglove-host 0.0.0.0` without --allow-remote: one line, exit 2, before
    anything starts (docs/security.md)."""
    from vfkit.cli import main

    rc = main(["ros2", "run", "--preset", "A3", "--foxglove", "0", "--foxglove-host", "0.0.0.0",
               "--seconds", "1"])
    err = capsys.readouterr().err
    assert rc == 2
    assert "--foxglove-host = '0.0.0.0'" in err and "--allow-remote" in err
    assert "watch the robots' live state" in err and len(err.strip().splitlines()) == 1
