"""``vfkit study --live``: the protocol in the browser, the demo's control loop for the trials.

Two servers on the loopback address: the study page (this module's HTTP server, on
``--port``; ``vfkit.userstudy.page``) and, in a frame of it, the demo's 3D view (viser, on
a free port), whose 1 kHz control process (``vfkit.viz.control_process``) records each trial
(``vfkit.userstudy.recorder``) and sends it back through a pipe; this process saves it in
the participant's session (``vfkit.userstudy.session``) before the page moves on.

Every request passes the run's guard (``vfkit.web``: its Host, its Origin, the token of the
address the command prints, in ``?token=`` or the ``X-Vfkit-Token`` header; docs/security.md).
One tab writes: ``POST /api/hello`` gives the first tab (or a reload of it, known by the
tab id it keeps in ``sessionStorage``) the writer's lease, sent back in ``X-Vfkit-Lease``;
another tab is a viewer (it can read ``/api/state``; its writes are refused with 409 and it
says so) until the writer has not been heard of for ``LEASE_S``. A writer that goes away
(closed, crashed, its machine asleep) during a trial stops that trial: it is not kept, and
the page that takes over starts it again.

The page's JSON API: ``GET /api/state`` (the current step, texts, trial progress, forces),
``POST /api/hello`` (a page loaded: a trial left running by a closed or reloaded page is
stopped, not kept), ``POST /api/step`` (a consent, an instructions page, a NASA-TLX form, the
open answer), ``POST /api/trial`` (start the current trial) and ``POST /api/input`` (device
samples, ``vfkit.userstudy.devices``).

Device samples go by a WebSocket (on ``input_port`` of ``/api/state``): the page sends each
sample as it takes it, one message each, and never waits for an answer. ``POST /api/input``
takes the same messages, for a page whose WebSocket is not (yet) open. Through HTTP the
page had to wait for each request's answer before the next (to keep the samples in order),
and on a loaded machine each request through the browser's network stack took 30-60 ms
(median; Chromium's per-request loader and its processes), so samples queued behind
round trips: p95 latency 100-250 ms. On one socket the messages stay in order without
waiting. The socket is served by a process of its own (``vfkit.userstudy.input_process``),
which integrates the samples and writes the handles into the control loop's input table:
in this process its threads waited for the GIL behind the scene thread and viser's.
"""

from __future__ import annotations

import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import numpy as np

from vfkit.errors import ConfigError, VfkitError
from vfkit.fileio import json_safe, loads_bounded
from vfkit.tlx import PAIRS, SUBSCALE_TEXT, SUBSCALES
from vfkit.userstudy.devices import DEVICES, InputStats
from vfkit.userstudy.input_process import InputProcess
from vfkit.userstudy.page import PAGE
from vfkit.userstudy.protocol import Protocol
from vfkit.userstudy.session import Session
from vfkit.viz import control_process as cp
from vfkit.viz.demo import OVERVIEW_CAMERA, DemoServer
from vfkit.web import TOKEN_HEADER, Guard, check_bind, display_address, new_token, tokens_equal
from vfkit.web.guard import token_from_query

#: the header the writer's requests carry its lease in
LEASE_HEADER = "X-Vfkit-Lease"
#: the writer tab is gone when not heard of for this long (s): its trial is stopped (the page
#: polls every 0.1 s; a hidden tab's timers run at least once a second)
LEASE_S = 5.0


class NotWriterError(VfkitError):
    """A request of a tab that does not hold the writer's lease (HTTP 409)."""


class StudyServer:
    def __init__(
        self, out: str | Path, participant: str, protocol: Protocol, *, host: str = "127.0.0.1",
        port: int = 8080, viser_port: int = 0, control_cpu: int | None = None, token: str | None = None,
        allow_remote: bool = False,
    ) -> None:
        check_bind(host, allow_remote=allow_remote)
        self.token = token or new_token()
        self.protocol = protocol
        self.session = Session.open(out, participant, protocol)
        presets = dict(protocol.presets)
        self.demo = DemoServer(host=host, port=viser_port, preset=protocol.conditions[0], presets=presets,
                               control_cpu=control_cpu, record_trials=True, token=self.token,
                               allow_remote=allow_remote, writer="none")
        self.demo.condition_locked = True
        self.writer_tab: str | None = None
        self.writer_lease: str | None = None
        self.writer_seen = 0.0  # time.monotonic() of the writer's last request
        self.guard: Guard | None = None
        self.host, self.requested_port = host, port
        self.lock = threading.Lock()
        self.serial = 0  # the recorded trial's serial number (control_process.IN_TRIAL)
        self.running: dict[str, Any] | None = None  # {"serial", "index", "t0"}
        self.last_error = ""
        self.saved_trials = 0
        self.display: dict[str, Any] = {}  # what the page said of its views (set_display)
        self._stop = threading.Event()
        self.http: ThreadingHTTPServer | None = None
        self._serving = False
        self.input: Any = None  # the input process (vfkit.userstudy.input_process.InputProcess)
        self.input_port = 0

    # -- lifecycle -------------------------------------------------------------------------
    @property
    def url(self) -> str:
        """The address the operator opens (the run's token in it)."""
        return f"http://{display_address(self.host)}:{self.port}/?token={self.token}"

    def start(self) -> None:
        import socket

        server = self

        class Handler(_Handler):
            study = server

        family = socket.AF_INET6 if ":" in self.host else socket.AF_INET

        class _Server(ThreadingHTTPServer):
            address_family = family

        self.http = _Server((self.host.strip("[]"), self.requested_port), Handler)
        self.http.daemon_threads = True
        self.port = int(self.http.server_address[1])
        self.guard = Guard.for_host(self.host, token=self.token)
        try:
            self.demo.start()
            self._start_input()
            self._study_view()
        except BaseException:
            self.stop()
            raise
        self._serving = True
        threading.Thread(target=self.http.serve_forever, name="vfkit-study-http", daemon=True).start()
        threading.Thread(target=self._receive, name="vfkit-study-trials", daemon=True).start()
        threading.Thread(target=self._watch_writer, name="vfkit-study-writer", daemon=True).start()

    def _study_view(self) -> None:
        """The demo's page for a participant: no condition chooser and no reset (the study
        sets both; the page names conditions by place only), its panel minimised (it would
        cover the views), and buttons that put this viewer's camera at the endoscope (the
        operators' view in the paper: the camera the masters' motion is mapped in) or at
        the overview (the study page shows both views; a viser page opened on its own has
        the buttons)."""
        d = self.demo
        d._cond.visible = False
        d._reset_button.visible = False
        assert d.server is not None
        # the viewer's panel off the views: its folders hidden (in a view narrower than viser's
        # mobile breakpoint the panel is a bottom sheet that minimising does not hide), the
        # side rail minimised where the view is wide, the camera buttons in a closed folder
        for h in d.panel_items:
            h.visible = False
        d.server.gui.main_panel.minimize()
        cam, site = d.camera, d.ws.suture_site
        gui = d.server.gui
        with gui.add_folder("Camera", expand_by_default=False):
            endo = gui.add_button("Endoscope view")
            over = gui.add_button("Overview")

        if d.writer is not None:  # every tab may move its own camera
            d.writer.view_only.update({endo._impl.uuid, over._impl.uuid})

        @endo.on_click
        def _(ev: Any) -> None:
            if ev.client is not None:
                ev.client.camera.position = tuple(float(x) for x in cam.position)
                ev.client.camera.look_at = tuple(float(x) for x in site)
                ev.client.camera.up_direction = tuple(float(x) for x in cam.R[:, 1])

        @over.on_click
        def _(ev: Any) -> None:
            if ev.client is not None:  # the demo's overview (DemoServer.start)
                o = OVERVIEW_CAMERA
                ev.client.camera.position = o["position"]
                ev.client.camera.look_at = o["look_at"]
                ev.client.camera.up_direction = o["up"]

    def _start_input(self) -> None:
        """The input process (``vfkit.userstudy.input_process``): the page's samples'
        WebSocket, and from now on the one writer of the control loop's input table (the
        demo's own writes, a handle dragged in a view, go through it)."""
        d = self.demo
        assert d._shm is not None  # the control process runs (demo.start)
        assert self.guard is not None
        page = Guard(token=self.token, names=self.guard.names, origin_ports=(self.port,))
        self.input = InputProcess(d._shm.name, d.camera.R, d.handle_home, host=self.host, guard=page)
        self.input_port = int(self.input.port)
        d.push_inputs_to = self.input.push

    def stop(self) -> None:
        """Stop every server and process (again: nothing more)."""
        self._stop.set()
        http, self.http = self.http, None
        if http is not None:
            if self._serving:
                http.shutdown()
            http.server_close()
        if self.input is not None:
            self.demo.push_inputs_to = None
            self.input.stop()
            self.input = None
        self.demo.stop()

    def wait(self) -> None:
        while not self._stop.is_set():
            self._stop.wait(0.5)

    # -- trials ----------------------------------------------------------------------------
    @property
    def table(self) -> Any:
        return self.demo._table

    def start_trial(self, index: int) -> None:
        with self.lock:
            step = self.session.current
            if step["index"] != index or step["kind"] not in ("trial", "practice"):
                raise ConfigError(
                    "step", index,
                    f"the current step when it is a trial (step {step['index']} is {step['kind']})",
                )
            if self.running is not None:
                raise ConfigError("trial", index, "a trial when none is running")
            d = self.demo
            with d.lock:
                d.preset = d.presets[step["condition"]]
                d.handle_pos = [p.copy() for p in d.handle_home]
                d.handle_wxyz = [np.array([1.0, 0.0, 0.0, 0.0]) for _ in range(2)]
                d.clutch = [False, False]
                d._push_inputs()
            if self.input is not None:  # the handles home and the samples' stats anew
                self.input.reset(d.handle_home)
            self.serial += 1
            self.table[cp.IN_TRIAL_TIMEOUT] = self.protocol.trial_timeout_s
            self.table[cp.IN_TRIAL] = float(self.serial)
            self.running = {"serial": self.serial, "index": index, "t0": time.time()}

    def set_display(self, display: Any) -> None:
        """What the page reported of its views (``/api/hello``): the WebGL renderer, whether
        it is a software one, whether the 3D views are in the page and their device pixel
        ratio (None: the browser's). Kept in each trial's meta as ``display``; fields
        other than these, or of another type, are dropped."""
        kept = display_fields(display)
        with self.lock:
            self.display = kept

    def abort_trial(self) -> None:
        with self.lock:
            self._abort_locked()

    def _abort_locked(self) -> None:
        if self.running is not None and self.table is not None:
            self.table[cp.IN_TRIAL] = 0.0
        self.running = None

    # -- one writer ------------------------------------------------------------------------
    def hello(self, tab: Any, display: Any) -> dict[str, Any]:
        """A page loaded (``/api/hello``): ``tab`` is the id it keeps in its tab's
        ``sessionStorage``. The writer's tab reloaded, or no writer heard of within
        ``LEASE_S``: this page becomes the writer (a trial left running is stopped, not
        kept) with a new lease. Else it is a viewer."""
        import secrets

        tab = tab if isinstance(tab, str) and 0 < len(tab) <= 64 else None
        now = time.monotonic()
        with self.lock:
            lapsed = self.writer_lease is None or now - self.writer_seen > LEASE_S
            same = tab is not None and self.writer_tab is not None and tokens_equal(tab, self.writer_tab)
            if not lapsed and not same:
                return {"role": "viewer", "error": VIEWER_TEXT}
            self._abort_locked()
            self.writer_tab, self.writer_lease, self.writer_seen = tab, secrets.token_urlsafe(24), now
            lease = self.writer_lease
        if self.input is not None:
            self.input.set_writer(lease)
        self.set_display(display)
        return {"role": "writer", "lease": lease}

    def check_writer(self, lease: str | None) -> None:
        """Raise ``NotWriterError`` unless ``lease`` is the writer's (and note it was heard)."""
        with self.lock:
            if self.writer_lease is None or not tokens_equal(lease, self.writer_lease):
                raise NotWriterError(VIEWER_TEXT)
            self.writer_seen = time.monotonic()

    def seen(self, lease: str | None) -> bool:
        """Whether ``lease`` is the writer's; if so the writer was heard from now."""
        try:
            self.check_writer(lease)
        except NotWriterError:
            return False
        return True

    def _watch_writer(self) -> None:
        """The writer not heard of within ``LEASE_S``: its trial is stopped (not kept, it starts
        again when a page takes over), and the lease is free."""
        while not self._stop.wait(0.2):
            with self.lock:
                if self.writer_lease is None or time.monotonic() - self.writer_seen <= LEASE_S:
                    continue
                if self.running is not None:
                    self._abort_locked()
                    self.last_error = ("the controlling page went away during the trial: the trial "
                                       "was stopped and is not kept; press Start to run it again")
                self.writer_tab = self.writer_lease = None
            if self.input is not None:
                self.input.set_writer(None)

    def _receive(self) -> None:
        conn = self.demo.trials_conn
        while not self._stop.is_set():
            try:
                if conn is None or not conn.poll(0.2):
                    continue
                serial, arrays, meta = conn.recv()
            except (EOFError, OSError):
                return
            with self.lock:
                run = self.running
                if run is None or run["serial"] != int(serial):
                    continue  # a trial the page stopped (reloaded or closed) is not kept
                meta = dict(meta, input=self._input_stats(), loop=_loop_stats(self.demo),
                            display=dict(self.display))
                try:
                    self.session.record_trial(run["index"], arrays, meta, workspace=self.demo.ws)
                    self.saved_trials += 1
                    self.last_error = ""
                except Exception as exc:  # noqa: BLE001 - shown on the page, the trial can be rerun
                    self.last_error = f"the trial could not be saved: {exc}"
                self.running = None
                self.table[cp.IN_TRIAL] = 0.0

    # -- the page's requests ---------------------------------------------------------------
    def state(self) -> dict[str, Any]:
        s = self.session
        step = s.current
        order = s.state["order"]
        if step["kind"] == "trial":  # blinded: the page names a condition by its place only
            step["condition_number"] = order.index(step["condition"]) + 1
        if step["kind"] == "tlx":
            step["condition_number"] = order.index(step["condition"]) + 1
        step.pop("condition", None)
        run = None
        with self.lock:
            if self.running is not None and self.table is not None:
                run = {"elapsed_s": time.time() - self.running["t0"],
                       "loops": float(self.table[cp.OUT_ANGLE]) / (2 * np.pi),
                       "steps": int(self.table[cp.OUT_TRIAL_STEPS])}
        f = self.demo.readout.forces_n
        p = self.protocol
        proc = self.demo._proc
        if proc is not None and not proc.is_alive():
            self.last_error = "the control loop has stopped: restart vfkit study --live (the session resumes)"
        if self.input is not None and not self.input.proc.is_alive():
            self.last_error = "the input process has stopped: restart vfkit study --live (it resumes)"
        return {
            "participant": s.participant, "position": s.position, "steps": len(s.state["steps"]),
            "step": step, "conditions": len(order), "trials_per_condition": p.trials_per_condition,
            "title": p.title, "consent": p.consent, "instructions": p.instructions,
            "open_question": p.open_question, "timeout_s": p.trial_timeout_s,
            "viser_port": self.demo.port, "viser_path": self.demo.view_path, "input_port": self.input_port,
            "running": run,
            "views": {"endoscope": self.demo.endoscope_view_params(),
                      "overview": self.demo.overview_view_params()},
            "heights_mm": [1e3 * h if np.isfinite(h) else None for h in self.demo.readout.height_m],
            "error": self.last_error,
            "forces_n": [[float(x) for x in self.demo.camera.R.T @ fi] for fi in f],
            "devices": list(DEVICES), "saved_trials": self.saved_trials,
            "tlx": {"subscales": [[k, *SUBSCALE_TEXT[k]] for k in SUBSCALES],
                    "pairs": [list(pr) for pr in PAIRS]},
        }

    def complete_step(self, index: int, result: dict[str, Any]) -> None:
        with self.lock:
            kind = self.session.current["kind"]
            if kind in ("trial", "practice"):
                raise ConfigError("step", index, "a step that is not a trial (trials end by themselves)")
            self.session.complete(int(index), result)

    def inputs(self, body: dict[str, Any]) -> int:
        """Device samples (``POST /api/input``): integrated into the handles and pushed to
        the control loop by the input process (as the WebSocket's); how many were used."""
        samples = body.get("samples")
        if not isinstance(samples, list):
            raise ConfigError("samples", samples, "a list of {t_ms, hands}")
        if self.input is None:
            return 0
        return self.input.inputs({"device": str(body.get("device", "")), "samples": samples[:256]})

    def _input_stats(self) -> dict[str, Any]:
        return self.input.stats() if self.input is not None else InputStats().as_dict()


#: what a viewer tab says (and a refused write answers)
VIEWER_TEXT = ("another tab controls this study: this one is a viewer and cannot change anything "
               f"(close the other tab; this one takes over {LEASE_S:.0f} s after)")


def display_fields(display: Any) -> dict[str, Any]:
    """The fields of a page's ``display`` report kept in a trial's meta: ``renderer`` (a
    string of at most 200 characters), ``software`` and ``views`` (booleans), ``view_dpr``
    (a number in (0, 8]); anything else, or of another type, is dropped."""
    d = display if isinstance(display, dict) else {}
    kept: dict[str, Any] = {}
    if isinstance(d.get("renderer"), str) and len(d["renderer"]) <= 200:
        kept["renderer"] = d["renderer"]
    for k in ("software", "views"):
        if isinstance(d.get(k), bool):
            kept[k] = d[k]
    dpr = d.get("view_dpr")
    if isinstance(dpr, (int, float)) and not isinstance(dpr, bool) and 0 < dpr <= 8:
        kept["view_dpr"] = dpr
    return kept


def _loop_stats(demo: Any) -> dict[str, Any]:
    st = demo.stats
    return {"steps": st.steps, "late_steps": st.late_steps, "skipped": st.skipped, "rate_hz": st.rate_hz,
            "priority": st.priority}


#: the largest request body (bytes): a message of MAX_SAMPLES device samples is ~60 kB
MAX_BODY = 1 << 20


class _Handler(BaseHTTPRequestHandler):
    """The page's requests. Kept-alive HTTP/1.1 connections with TCP_NODELAY, and each
    response in one write: with the base class's defaults (a connection per request, the
    headers and the body as two writes) a response's body waited behind Nagle's algorithm
    for the browser's delayed ACK (~40 ms on Linux), and the page's next input batch
    behind it: the input-to-command latency was 100-160 ms at p95 with ~48 ms round trips."""

    study: StudyServer
    protocol_version = "HTTP/1.1"
    disable_nagle_algorithm = True

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - the base's name
        pass

    def _send(self, code: int, body: bytes, ctype: str = "application/json", *, page: bool = False) -> None:
        try:
            self.send_response(code)
            self.send_header("Content-Type", ctype)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            if page:  # the token in the address goes to no other site; no other site frames the page
                self.send_header("Referrer-Policy", "no-referrer")
                self.send_header("Content-Security-Policy", "frame-ancestors 'none'")
            self._headers_buffer.append(b"\r\n" + body)  # type: ignore[attr-defined]
            self.flush_headers()  # headers and body in one write
        except (BrokenPipeError, ConnectionResetError):
            pass  # a page closed or reloaded while its request was answered

    def _json(self, code: int, data: Any) -> None:
        self._send(code, json.dumps(json_safe(data), allow_nan=False).encode())

    def _refused(self) -> bool:
        """The guard (``vfkit.web``): a request of another Host, Origin or without this run's
        token is answered 403 with the reason (and nothing else is done)."""
        g = self.study.guard
        hosts, origins = self.headers.get_all("Host") or [], self.headers.get_all("Origin") or []
        tokens = self.headers.get_all(TOKEN_HEADER) or []
        token = tokens[0] if len(tokens) == 1 else token_from_query(self.path) if not tokens else None
        why = "refused: not started" if g is None else g.refuse(
            host=hosts[0] if len(hosts) == 1 else None,
            origin=None if not origins else origins[0] if len(origins) == 1 else "(several)",
            token=token, port=self.study.port)
        if why is None:
            return False
        self.close_connection = True
        self._json(403, {"error": why})
        return True

    def do_GET(self) -> None:  # noqa: N802 - http.server's name

        if self._refused():
            return
        path = self.path.split("?", 1)[0]
        if path in ("/", "/index.html"):
            self._send(200, PAGE.encode(), "text/html; charset=utf-8", page=True)
        elif path == "/api/state":
            st = self.study.state()
            st["role"] = "writer" if self.study.seen(self.headers.get(LEASE_HEADER)) else "viewer"
            self._json(200, st)
        else:
            self._send(404, b"{}")

    def _body(self) -> dict[str, Any]:
        ctype = (self.headers.get("Content-Type") or "").split(";")[0].strip().lower()
        if ctype != "application/json":  # a form or text/plain: what a foreign page can send unasked
            raise ConfigError("Content-Type", ctype, "application/json")
        n = int(self.headers.get("Content-Length", "0"))
        if not 0 <= n <= MAX_BODY:
            raise ConfigError("Content-Length", n, f"at most {MAX_BODY} bytes")

        body = loads_bounded(self.rfile.read(n) or b"{}", what="the request body")
        if not isinstance(body, dict):
            raise ConfigError("body", type(body).__name__, "a JSON object")
        return body

    def do_POST(self) -> None:  # noqa: N802
        if self._refused():
            return
        try:
            body = self._body()
            s = self.study
            path = self.path.split("?", 1)[0]
            if path == "/api/hello":
                self._json(200, s.hello(body.get("tab"), body.get("display")))
                return
            if path not in ("/api/input", "/api/trial", "/api/step"):
                self._send(404, b"{}")
                return
            s.check_writer(self.headers.get(LEASE_HEADER))
            if path == "/api/input":
                self._json(200, {"used": s.inputs(body)})
            elif path == "/api/trial":
                s.start_trial(int(body.get("index", -1)))
                self._json(200, {"ok": True})
            else:
                s.complete_step(int(body.get("index", -1)), body.get("result") or {})
                self._json(200, {"ok": True})
        except NotWriterError as exc:
            self._json(409, {"error": str(exc), "role": "viewer"})
        except (VfkitError, ValueError, TypeError) as exc:
            self._json(400, {"error": str(exc)})
