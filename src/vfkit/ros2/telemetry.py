"""What the live node records and shows while it runs: ``vfkit ros2 run --record OUT.mcap``
and ``--foxglove PORT`` (docs/ros2.md).

Both carry the channels of ``vfkit export`` (docs/export.md), built by the same code
(``vfkit.interop.mcap_export``: the same topics, types, schemas, CDR encoders and, in the
file, the same MCAP ``ros2`` profile), from the live loop's data instead of a trial log:
the measured joint positions and the commanded joint velocities, the tooltip frames the
controller computed at them, the targets the guard holds, the forces sent to the masters,
and every fixture's distance and margin computed from those tooltips.

The 1 kHz loop never waits for either. Every ``every`` cycles (the record rate, else the
Foxglove rate) it puts one tuple of references to that cycle's own arrays (t, q, q_dot, the
two tooltip states, the two targets, the two forces: each array is new every cycle and never
changed afterwards) into a slot of a bounded ring buffer (about 2 us of CPU, measured here),
or drops the cycle and counts it when the buffer is full; nothing else happens in the loop.
A writer thread takes the slots every ``DRAIN_S``, packs them into rows, encodes them in
batches and writes them to the file (every row) and to the Foxglove server (the first row of
each 1/``foxglove_rate_hz`` interval). Writing costs about 0.25 ms of CPU per recorded step
(the ``mcap`` package's writer, ~20 messages a step), hence a default record rate of 100 Hz.
While the telemetry runs, the interpreter's GIL switch interval is ``SWITCH_INTERVAL_S``
(not 5 ms), so the loop thread, woken for its release, waits at most that long for the
writer to yield.

The file is written as ``NAME.partial.mcap`` and renamed to ``NAME.mcap`` once its summary is
written, when the node stops (``--seconds``, Ctrl-C, SIGTERM, or an error: the closing is in
a ``finally``). A ``.partial.mcap`` left behind is a run killed outright (SIGKILL, power):
its chunks up to the last flushed one are readable (``mcap recover``).

The Foxglove SDK's server checks no Origin and no token: it listens on 127.0.0.1 behind a
TLS certificate made for the run (no browser opens it), and the run's guard
(``vfkit.web.proxy``, a process of its own) listens on ``--foxglove-host:PORT``, accepting
only this machine's pages or Foxglove's web app with the printed token (docs/security.md).
"""

from __future__ import annotations

import math
import os
import sys
import threading
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from vfkit.errors import ConfigError
from vfkit.interop import mcap_export as mx
from vfkit.interop import ros2_messages as msgs
from vfkit.interop.mcap_export import BagWriter, meta_stream, tf_static_streams, time_order
from vfkit.quat import Array
from vfkit.teleop.master import default_camera
from vfkit.web import Guard, display_address, new_token, remote_warning
from vfkit.web.proxy import GuardedProxy, self_signed
from vfkit.workspace import workspace_to_dict

#: the writer thread takes the rows this often (s)
DRAIN_S = 0.02
#: the GIL switch interval while the telemetry runs (s; CPython's default is 5 ms)
SWITCH_INTERVAL_S = 2.5e-4
#: rows the ring buffer holds, in seconds of rows at the push rate
BUFFER_S = 2.0
#: /vfkit/meta and /tf_static are sent to Foxglove again this often (s), for viewers that
#: connect late (a WebSocket channel has no latching)
FOXGLOVE_LATCH_S = 1.0
#: the pages besides this machine's own that may open the Foxglove stream (with the token):
#: Foxglove's web app (the desktop app sends no Origin)
FOXGLOVE_ORIGINS = ("https://app.foxglove.dev",)
PARTIAL = ".partial"


def partial_path(out: Path) -> Path:
    """Where the recording is written while the node runs: ``NAME.partial.mcap``."""
    return out.with_name(out.stem + PARTIAL + out.suffix)


class _Layout:
    """Column slices of a row: t, q, q_dot, tip1, l1, r1, tip2, l2, r2, target1, target2,
    force1, force2 (r: rotation quaternions w, x, y, z)."""

    VECTORS = ("tip1", "l1", "tip2", "l2", "target1", "target2", "force1", "force2")

    def __init__(self, n: int) -> None:
        sizes = [("t", 1), ("q", n), ("qd", n), ("tip1", 3), ("l1", 3), ("r1", 4), ("tip2", 3),
                 ("l2", 3), ("r2", 4), ("target1", 3), ("target2", 3), ("force1", 3), ("force2", 3)]
        self.cols: dict[str, slice] = {}
        k = 0
        for name, size in sizes:
            self.cols[name] = slice(k, k + size)
            k += size
        self.width = k


def _xyzw(r: Array) -> Array:
    """(N, 4) ROS quaternions (x, y, z, w), unit, w >= 0, of vfkit's (w, x, y, z) rows (as
    ``ros2_messages.quaternion_xyzw`` for one)."""
    n = np.linalg.norm(r, axis=1, keepdims=True)
    n = np.where(r[:, :1] < 0, -n, n)
    return r[:, [1, 2, 3, 0]] / n


class Telemetry:
    """The live node's recorder and Foxglove stream; ``push`` is the loop's only call."""

    def __init__(
        self,
        *,
        workspace: Any,
        preset: Any,
        loop_rate_hz: float,
        record: str | Path | None = None,
        record_rate_hz: float | None = None,
        foxglove_port: int | None = None,
        foxglove_host: str = "127.0.0.1",
        foxglove_rate_hz: float = 50.0,
        meta: dict[str, Any] | None = None,
        log: Any = None,
    ) -> None:
        self.ws = workspace
        self.preset = preset
        self.log = log or (lambda msg: print(f"vfkit ros2: {msg}", file=sys.stderr, flush=True))
        self.out = Path(record) if record is not None else None
        if self.out is not None and self.out.suffix != ".mcap":
            raise ConfigError("--record", str(self.out), "a file name ending in .mcap (as vfkit export)")
        for name, v in (("--record-rate-hz", record_rate_hz), ("--foxglove-rate-hz", foxglove_rate_hz)):
            ok = isinstance(v, int | float) and math.isfinite(v) and 0 < v <= loop_rate_hz
            if v is not None and not ok:
                raise ConfigError(name, v, f"a rate in Hz > 0, at most the loop's {loop_rate_hz:g} Hz")
        if foxglove_port is not None and not (isinstance(foxglove_port, int) and 0 <= foxglove_port <= 65535):
            raise ConfigError("--foxglove", foxglove_port, "a TCP port 0..65535 (0: any free port)")
        self.record_rate_hz = float(record_rate_hz or loop_rate_hz)
        self.foxglove_port = foxglove_port
        self.foxglove_host = foxglove_host
        self.foxglove_rate_hz = float(foxglove_rate_hz)
        self.loop_rate_hz = float(loop_rate_hz)
        push_hz = self.record_rate_hz if self.out is not None else self.foxglove_rate_hz
        #: the loop pushes one row every ``every`` cycles
        self.every = max(1, int(round(loop_rate_hz / push_hz)))
        self.n = int(sum(r.n for r in workspace.robots))
        self.lay = _Layout(self.n)
        self.cap = max(64, int(BUFFER_S * loop_rate_hz / self.every))
        self._slots: list[Any] = [None] * self.cap
        self._last_t = -math.inf
        self._t0_ns = 0
        self._w = 0  # rows pushed (the loop's counter)
        self._r = 0  # rows taken (the writer's)
        self._k = 0
        self.dropped = 0
        self.rows_written = 0
        self.rows_streamed = 0
        self.failed: str | None = None
        self.meta = dict(meta or {})
        self.start_ns = 0
        self.path: Path | None = None
        self.url: str | None = None  # the address to open, with the run's token
        self.address: str | None = None  # the same without the token (kept in summaries)
        self.token: str | None = None
        self.port: int | None = None
        self._proxy: Any = None
        self._fh: Any = None
        self._bag: Any = None
        self._fox: Any = None
        self._fox_channels: dict[str, Any] = {}
        self._fox_bucket = -1
        self._latched_streams: list[Any] = []
        self._fox_latch_t = -math.inf
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._switch: float | None = None
        self._closed = False

    @property
    def active(self) -> bool:
        return self.out is not None or self.foxglove_port is not None

    # -- start and stop --------------------------------------------------------------------
    def start(self) -> None:
        """Open the file and start the server (errors here, before the loop runs), then the
        writer thread."""
        if self.out is not None:
            self.path = partial_path(self.out)
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fh = open(self.path, "wb")  # noqa: SIM115 - closed in close()
            self._bag = BagWriter(self._fh)
            self.log(f"recording to {self.path} (renamed to {self.out.name} when the node stops)")
        if self.foxglove_port is not None:
            try:
                import foxglove
            except ImportError:
                self._abandon_file()
                raise ConfigError(
                    "--foxglove", self.foxglove_port, "pip install 'vfkit[ros2]' (foxglove-sdk)"
                ) from None
            self._start_foxglove(foxglove)
        self._warm_up()
        self._switch = sys.getswitchinterval()
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        self._thread = threading.Thread(target=self._run, name="vfkit-telemetry", daemon=True)
        self._thread.start()

    def _start_foxglove(self, foxglove: Any) -> None:
        """The SDK's server on 127.0.0.1 behind TLS only this run can open, and in front of it
        the run's guard on ``foxglove_host:foxglove_port`` (``vfkit.web.proxy``): Host, Origin
        (this machine's pages or Foxglove's web app) and the token in ``?token=``."""
        cert, key = self_signed()
        ctx = foxglove.Context()
        try:
            server = foxglove.start_server(name="vfkit", host="127.0.0.1", port=0, context=ctx,
                                           tls_cert=cert, tls_key=key)
        except Exception as exc:  # the SDK raises its own error type
            self._abandon_file()
            raise ConfigError("--foxglove", self.foxglove_port,
                              f"the Foxglove server to start ({exc})") from None
        self._fox = (foxglove, ctx, server)
        self.token = new_token()
        guard = Guard.for_host(self.foxglove_host, token=self.token, extra_origins=FOXGLOVE_ORIGINS)
        try:
            self._proxy = GuardedProxy(host=self.foxglove_host, port=int(self.foxglove_port or 0),
                                       upstream_port=int(server.port), cert_pem=cert, guard=guard)
        except ConfigError:
            server.stop()
            self._fox = None
            self._abandon_file()
            raise
        self.port = self._proxy.port
        self.address = f"ws://{display_address(self.foxglove_host)}:{self.port}"
        self.url = f"{self.address}/?token={self.token}"
        warn = remote_warning(self.foxglove_host, "the Foxglove stream")
        if warn:
            self.log(warn)
        self.log(f"Foxglove: open a Foxglove WebSocket connection to {self.url}")

    def _warm_up(self) -> None:
        """Build and encode one row's messages once, before the loop runs: the first call of
        the distance functions loads (or, after a change, compiles) their numba code, which
        holds the GIL for up to seconds; in the writer thread that would stall the loop."""
        c = self.lay.cols
        row = np.zeros((1, self.lay.width))
        row[0, c["q"]] = np.asarray(self.ws.q0, dtype=float)
        for k in ("l1", "l2"):
            row[0, c[k]] = (0.0, 0.0, 1.0)
        for k in ("r1", "r2"):
            row[0, c[k]] = (1.0, 0.0, 0.0, 0.0)
        row[0, c["tip2"]] = (0.01, 0.0, 0.0)
        for st in self.streams(row):
            st.encode(0, int(st.times_ns[0]))

    def _abandon_file(self) -> None:
        if self._fh is not None and self.path is not None:
            self._fh.close()
            self.path.unlink(missing_ok=True)
            self._fh = self._bag = None

    def close(self, notes: dict[str, str] | None = None) -> dict[str, Any]:
        """Stop the writer (it writes what is left), finish the file and rename it, stop the
        server; a summary. Safe to call twice."""
        if self._closed:
            return self.summary()
        self._closed = True
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=30.0)
        if self._switch is not None:
            sys.setswitchinterval(self._switch)
        try:
            if self._thread is not None and self._thread.is_alive():
                self.failed = self.failed or "the writer did not finish within 30 s"
                self.log(f"telemetry: {self.failed}; the recording stays at {self.path}")
            elif self._bag is not None and self.path is not None and self.out is not None:
                meta = {
                    "rows_written": str(self.rows_written),
                    "rows_dropped": str(self.dropped),
                    "record_rate_hz": f"{self.record_rate_hz:g}",
                    "start_time_ns": str(self.start_ns),
                    "docs": "docs/ros2.md",
                } | {k: str(v) for k, v in (notes or {}).items()}
                if self.failed:
                    meta["writer_error"] = self.failed
                try:
                    self._bag.finish({"vfkit.ros2.record": meta})
                    self._fh.close()
                except Exception as exc:  # a full disk: what was written stays, named partial
                    self.failed = self.failed or f"{type(exc).__name__}: {exc}"
                    self.log(f"telemetry: could not finish the recording ({exc}); it stays at {self.path}")
                else:
                    # imported here, not at the top: the MCAP export loads only when a recording ends
                    from vfkit.interop.mcap_export import make_readable

                    make_readable(self.path)
                    os.replace(self.path, self.out)
                    self.log(f"recorded {self.rows_written} steps to {self.out} ({self.dropped} dropped)")
        finally:
            if self._fh is not None and not self._fh.closed:
                self._fh.close()
            if self._proxy is not None:
                self._proxy.stop()
            if self._fox is not None:
                self._fox[2].stop()
        return self.summary()

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = {"rows_dropped": self.dropped}
        if self.out is not None:
            done = self._closed and self.out.is_file() and not (self.path and self.path.exists())
            out |= {"record": str(self.out if done else self.path), "rows_written": self.rows_written,
                    "record_rate_hz": self.record_rate_hz}
        if self.url is not None:
            out |= {"foxglove": self.address, "rows_streamed": self.rows_streamed,
                    "foxglove_rate_hz": self.foxglove_rate_hz}
        if self.failed:
            out["writer_error"] = self.failed
        return out

    # -- the loop's call ----------------------------------------------------------------------
    def push(self, now_s: float, q: Array, q_dot: Array, states: Any, targets: Any, forces: Any) -> None:
        """One cycle's data into the ring buffer (every ``every`` cycles): references to the
        cycle's own arrays (each is new every cycle and never changed after), so the loop
        copies nothing. When the buffer is full (the writer fell behind) the cycle is dropped
        and counted: never a wait."""
        k = self._k
        self._k = k + 1
        if k % self.every or now_s <= self._last_t:
            return
        w = self._w
        if w - self._r >= self.cap or self.failed:
            self.dropped += 1
            return
        if w == 0:  # the bag's time of the loop's t = 0 (wall clock, ns since the epoch)
            self._t0_ns = time.time_ns() - int(round(now_s * 1e9))
        self._slots[w % self.cap] = (now_s, q, q_dot, states, targets, forces)
        self._last_t = now_s
        self._w = w + 1  # published after the slot is filled (one writer, one reader)

    # -- the writer thread --------------------------------------------------------------------
    def _run(self) -> None:
        try:
            while not self._stop.wait(DRAIN_S):
                self._drain()
            self._drain()  # what the loop pushed before it stopped
        except Exception as exc:  # a full disk, a closed server...: the loop goes on, rows drop
            self.failed = f"{type(exc).__name__}: {exc}"
            self.log(f"telemetry stopped: {self.failed}; the loop goes on, further rows are dropped")

    def _latched(self) -> list[Any]:
        """/vfkit/meta and /tf_static at the loop's t = 0 (once the first cycle fixed it)."""
        cam = default_camera(self.ws.suture_site)
        self.meta = {
            "source": "vfkit ros2 run",
            "preset": asdict(self.preset),
            "camera_R": cam.R.tolist(),
            "workspace": workspace_to_dict(self.ws),
            "loop_rate_hz": self.loop_rate_hz,
            "record_rate_hz": self.record_rate_hz if self.out is not None else None,
            "foxglove_rate_hz": self.foxglove_rate_hz if self.foxglove_port is not None else None,
            "start_time_ns": self.start_ns,
        } | self.meta
        first = np.array([self.start_ns], dtype=np.int64)
        latched = [meta_stream(first, self.meta, "vfkit ros2 run: the node's set-up")]
        return latched + tf_static_streams(first, self.ws, self.meta["camera_R"], {})

    def _drain(self) -> None:
        r, w = self._r, self._w
        if r < w and not self._latched_streams:  # the first rows: the time base is known now
            self.start_ns = self._t0_ns
            self._latched_streams = self._latched()
            if self._bag is not None:
                self._bag.write(self._latched_streams)
        while r < w:
            m = min(w - r, 256)  # batches: the GIL is handed back between them
            rows = np.empty((m, self.lay.width))
            for j in range(m):
                k = (r + j) % self.cap
                t, q, q_dot, (s1, s2), (g1, g2), (f1, f2) = self._slots[k]
                self._slots[k] = None
                rows[j, 0] = t
                np.concatenate((q, q_dot, s1.t, s1.l, s1.r, s2.t, s2.l, s2.r, g1.t, g2.t, f1, f2),
                               out=rows[j, 1:])
            r += m
            self._r = r
            self._emit(rows)
        if self._fox is not None:
            self._relatch()

    def streams(self, rows: Array) -> list[Any]:
        """The export's channels (joint states, tooltip and target poses, master wrenches,
        guide error, constraint distances and margins) of ``rows``."""
        c = self.lay.cols
        t = rows[:, 0]
        ns = self.start_ns + np.rint(t * 1e9).astype(np.int64)
        v = {k: rows[:, c[k]] for k in _Layout.VECTORS}
        src = "the controller's tooltip frame at the measured q"
        rots: dict[int, tuple[Array | None, str]] = {
            1: (_xyzw(rows[:, c["r1"]]), src), 2: (_xyzw(rows[:, c["r2"]]), src)
        }
        q = rows[:, c["q"]]
        skipped: dict[str, str] = {}
        js = "q measured (the robots' joint states); velocity: the commanded q_dot"
        streams = [mx.joint_state_stream(ns, self.ws, q, rows[:, c["qd"]], js)]
        streams += mx.pose_streams(ns, v, rots, (), skipped)
        streams += mx.wrench_streams(ns, v, skipped)
        streams += mx.distance_streams(ns, v, ws=self.ws, preset=self.preset, q=q, t=t, skipped=skipped)
        return streams

    def _emit(self, rows: Array) -> None:
        if self._bag is not None:
            self._bag.write(self.streams(rows))
            self._fh.flush()
            self.rows_written += len(rows)
        if self._fox is not None:
            bucket = np.floor(rows[:, 0] * self.foxglove_rate_hz + 1e-9).astype(np.int64)
            prev = np.concatenate(([self._fox_bucket], bucket[:-1]))
            pick = bucket > prev  # the first row of each 1/rate interval
            self._fox_bucket = int(bucket[-1])
            if pick.any():
                self._fox_log(self.streams(rows[pick]))
                self.rows_streamed += int(pick.sum())

    def _fox_log(self, streams: list[Any], stamp_ns: int | None = None) -> None:
        foxglove, ctx, _ = self._fox
        streams = [s for s in streams if len(s.times_ns)]
        chans = []
        for s in streams:
            ch = self._fox_channels.get(s.topic)
            if ch is None:
                schema = foxglove.Schema(
                    name=s.schema, encoding="ros2msg", data=msgs.DEFINITIONS[s.schema].encode("utf-8")
                )
                ch = self._fox_channels[s.topic] = foxglove.Channel(
                    s.topic, schema=schema, message_encoding="cdr", context=ctx
                )
            chans.append(ch)
        s_ord, i_ord, t_ord = time_order(streams)
        for sn, i, t in zip(s_ord.tolist(), i_ord.tolist(), t_ord.tolist()):
            st = t if stamp_ns is None else stamp_ns
            chans[sn].log(streams[sn].encode(i, st), log_time=st)

    def _relatch(self) -> None:
        now = time.monotonic()
        if self._latched_streams and now - self._fox_latch_t >= FOXGLOVE_LATCH_S:
            self._fox_latch_t = now
            self._fox_log(self._latched_streams, stamp_ns=time.time_ns())
