"""The page's device samples in their own process (``vfkit study --live``).

The study page sends each device sample as one WebSocket message (``vfkit.userstudy.page``).
A small process of its own receives them, integrates them into the master handles
(``vfkit.userstudy.devices.RateIntegrator``) and writes the handles into the control
loop's shared input table (``vfkit.viz.control_process``, its seqlock), as the study
server's process did before. There the socket's threads waited for the GIL behind the
scene thread (about 5 ms of Python per 30 Hz tick), viser's asyncio threads and the HTTP
handlers: on the 2-core machine without a GPU, with the page's two 3D views drawn, the
server's side (from the kernel's receipt of a sample to the handle written) reached
60-170 ms in the slowest 5 % of samples (docs/user-study.md). This process holds its own
GIL and nothing else, and asks for SCHED_FIFO at ``INPUT_PRIORITY`` (below the control
loop's 10: the loop still preempts it), else a raised nice level (best effort; what was
granted is ``InputProcess.priority``).

It is then the only writer of the input table's seqlock: what the study server's process
writes there (a handle dragged in a view, the preset, a trial's start pose) goes through
this process (``InputProcess.push``, ``InputProcess.reset``), so two writers never
interleave. The latency is measured as before: from the page's sample time (``Date.now()``)
to the handle written into the table.

The socket serves only the study page: each handshake passes the run's guard
(``vfkit.web``: Host, Origin the study page's, the token in ``?token=``), and only the
writer tab's socket (``?lease=`` the writer's lease, ``vfkit.userstudy.live``) is read: a
socket of another lease is closed (code 4409) when it opens or when the lease moves.

The process ends with its parent however that ends (``vfkit.procs.bind_to_parent``), and
on ``InputProcess.stop``.
"""

from __future__ import annotations

import threading
import time
from multiprocessing import shared_memory
from typing import Any

import numpy as np

from vfkit.fileio import loads_bounded
from vfkit.procs import bind_to_parent, stop_child
from vfkit.userstudy.devices import DEVICES, RateIntegrator
from vfkit.viz import control_process as cp
from vfkit.web import guarded, tokens_equal

#: SCHED_FIFO priority of the input process: above every normal process (the browser),
#: below the control loop's (``control_process._realtime_priority``: 10)
INPUT_PRIORITY = 5
#: the nice level asked for when SCHED_FIFO is refused
INPUT_NICE = -5
#: at most this many samples of one message are used (as ``StudyServer.inputs``)
MAX_SAMPLES = 256


def _priority() -> str:
    """Best effort: SCHED_FIFO at INPUT_PRIORITY, else nice INPUT_NICE; what was granted.
    Called in the main thread before any other starts: the threads inherit it."""
    import os

    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(INPUT_PRIORITY))
        return f"SCHED_FIFO {INPUT_PRIORITY}"
    except (OSError, AttributeError):
        pass
    try:
        os.setpriority(os.PRIO_PROCESS, 0, INPUT_NICE)
        return f"nice {INPUT_NICE}"
    except (OSError, AttributeError):
        return "normal priority"


class _Inputs:
    """The integrator and the table, shared by the socket's threads and the commands."""

    def __init__(self, table: np.ndarray, camera_R: Any, home: Any, *, leased: bool = True) -> None:
        self.table = table
        home = [np.asarray(h, dtype=float) for h in home]
        self.rates = RateIntegrator(np.asarray(camera_R, dtype=float), home)
        self.lock = threading.Lock()
        self.lease: str | None = None  # the writer tab's lease (None: no tab may write)
        self.leased = leased  # False: any socket writes (an unguarded process: a test's)
        self.sockets: set[Any] = set()

    def writer_ok(self, lease: str | None) -> bool:
        if not self.leased:
            return True
        cur = self.lease
        return cur is not None and tokens_equal(lease, cur)

    def _write(self, fields: dict[int, Any]) -> None:
        cp.write_seq(self.table, cp.IN_SEQ, fields)

    def samples(self, body: dict[str, Any]) -> int:
        """One message's samples (``StudyServer.inputs``): integrated, the handles written;
        how many were used (a malformed sample is dropped and counted as rejected)."""
        samples = body.get("samples")
        if not isinstance(samples, list):
            return 0
        dev = str(body.get("device", ""))
        used = 0
        ts = []
        with self.lock:
            r = self.rates
            if dev in DEVICES:
                r.stats.device = dev
            for smp in samples[:MAX_SAMPLES]:
                if isinstance(smp, dict) and r.sample(smp.get("t_ms"), smp.get("hands")):
                    used += 1
                    ts.append(float(smp["t_ms"]))
            if used:
                self._write({cp.IN_HPOS: np.concatenate(r.pos), cp.IN_HWXYZ: np.concatenate(r.wxyz),
                             cp.IN_CLUTCH: np.array(r.clutch, dtype=float)})
                now = time.time() * 1e3
                r.stats.latencies_ms.extend(now - t for t in ts)
        return used

    def command(self, msg: tuple[Any, ...]) -> Any:
        kind = msg[0]
        if kind == "push":  # the study server's own write (a dragged handle, the preset)
            with self.lock:
                self._write(msg[1])
            return None
        if kind == "reset":  # a trial starts: the handles home, the integrator and stats anew
            home = [np.asarray(h, dtype=float) for h in msg[1]]
            with self.lock:
                r = self.rates
                r.reset(home)
                r.clutch = [False, False]
                r.stats = type(r.stats)(device=r.stats.device)
                self._write({cp.IN_HPOS: np.concatenate(r.pos), cp.IN_HWXYZ: np.concatenate(r.wxyz),
                             cp.IN_CLUTCH: np.zeros(2)})
            return True
        if kind == "writer":  # the writer's lease moved: other sockets are closed
            with self.lock:
                self.lease = msg[1]
                socks = list(self.sockets)
            for ws in socks:  # closed in threads: a close waits for the page's answer
                if not self.writer_ok(getattr(ws, "vfkit_lease", None)):
                    threading.Thread(target=ws.close, args=(4409, "another tab controls the study"),
                                     daemon=True).start()
            return None
        if kind == "stats":
            with self.lock:
                return self.rates.stats.as_dict()
        if kind == "inputs":  # POST /api/input
            return self.samples(msg[1])
        raise ValueError(f"unknown command {kind!r}")


def input_main(
    shm_name: str, camera_R: Any, home: Any, host: str, conn: Any, parent_pid: int | None = None,
    guard: Any = None,
) -> None:
    """The input process: a WebSocket server on ``host`` (a free port) for the page's
    samples, and the study server's commands on ``conn`` (one end of a duplex
    ``multiprocessing.Pipe``). Sends ``("ready", port, priority)`` once it listens, then
    answers each command that has an answer (see ``InputProcess``); ends on ``("stop",)``,
    a closed pipe, SIGTERM or its parent's end."""
    import os
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the study server's
    signal.signal(signal.SIGTERM, cp._on_sigterm)
    if parent_pid is not None:
        bind_to_parent(parent_pid)
    prio = _priority()
    shm = shared_memory.SharedMemory(name=shm_name)
    ws_server: Any = None
    try:
        from websockets.sync.server import serve

        inp = _Inputs(np.ndarray((cp.SIZE,), dtype=np.float64, buffer=shm.buf), camera_R, home,
                      leased=guard is not None)


        def handler(ws: Any) -> None:
            from urllib.parse import parse_qs, urlsplit

            q = parse_qs(urlsplit(ws.request.path).query).get("lease", [None])
            ws.vfkit_lease = q[0] if len(q) == 1 else None
            with inp.lock:
                inp.sockets.add(ws)
            try:
                if not inp.writer_ok(ws.vfkit_lease):
                    ws.close(4409, "another tab controls the study")
                    return
                for msg in ws:
                    if not inp.writer_ok(ws.vfkit_lease):
                        ws.close(4409, "another tab controls the study")
                        return
                    try:
                        body = loads_bounded(msg, what="a device message")
                        if isinstance(body, dict):
                            inp.samples(body)
                    except (ValueError, TypeError, KeyError, AttributeError):
                        continue  # a malformed message is dropped, as a malformed sample
            except Exception:  # noqa: BLE001 - a closed page's socket
                return
            finally:
                with inp.lock:
                    inp.sockets.discard(ws)

        ws_server = serve(handler, host.strip("[]"), 0, compression=None, max_size=1 << 20,
                          ping_interval=None, process_request=guarded(guard) if guard is not None else None)
        threading.Thread(target=ws_server.serve_forever, name="vfkit-input-ws", daemon=True).start()
        conn.send(("ready", int(ws_server.socket.getsockname()[1]), prio, os.getpid()))
        while True:
            try:
                msg = conn.recv()
            except (EOFError, OSError):
                return
            if not isinstance(msg, tuple) or not msg or msg[0] == "stop":
                return
            try:
                out = inp.command(msg)
            except Exception as exc:  # noqa: BLE001 - answered, the process keeps running
                out = ("error", str(exc))
            if msg[0] not in ("push", "writer"):  # these two are not answered
                conn.send(out)
    finally:
        if ws_server is not None:
            ws_server.shutdown()
        try:
            shm.close()
        except BufferError:  # the table's view is still referenced: the process's exit unmaps it
            pass


class InputProcess:
    """The study server's handle on the input process (see the module docstring)."""

    def __init__(self, shm_name: str, camera_R: Any, home: Any, host: str = "127.0.0.1", *,
                 guard: Any = None) -> None:
        """``guard``: the ``vfkit.web.Guard`` every handshake passes (None: none, a test's)."""
        import multiprocessing as mp
        import os

        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe(duplex=True)
        self._lock = threading.Lock()  # one command and its answer at a time
        self.proc = ctx.Process(
            target=input_main,
            args=(shm_name, np.asarray(camera_R, dtype=float), [np.asarray(h, dtype=float) for h in home],
                  host, child, os.getpid(), guard),
            name="vfkit-input", daemon=True,
        )
        self.proc.start()
        child.close()
        try:
            if not self._conn.poll(120.0):
                raise EOFError
            _, self.port, self.priority, self.pid = self._conn.recv()
        except (EOFError, OSError, ValueError) as exc:
            self.stop()
            raise RuntimeError("vfkit study: the input process did not start (see above)") from exc

    def _ask(self, *msg: Any) -> Any:
        with self._lock:
            self._conn.send(msg)
            out = self._conn.recv()
        if isinstance(out, tuple) and out and out[0] == "error":
            raise RuntimeError(f"the input process: {out[1]}")
        return out

    def push(self, fields: dict[int, Any]) -> None:
        """Write these input-table slots (``{slot: values}``), through the one writer."""
        with self._lock:
            self._conn.send(("push", fields))

    def reset(self, home: Any) -> None:
        """A trial starts: the handles at ``home`` (identity orientation, clutches open),
        the integrator and the input stats anew (the device kept). Returns once written."""
        self._ask("reset", [np.asarray(h, dtype=float) for h in home])

    def set_writer(self, lease: str | None) -> None:
        """The writer tab's lease (None: none): other sockets are closed, new ones refused."""
        with self._lock:
            self._conn.send(("writer", lease))

    def stats(self) -> dict[str, Any]:
        """``InputStats.as_dict()`` of the samples since the last ``reset``."""
        return dict(self._ask("stats"))

    def inputs(self, body: dict[str, Any]) -> int:
        """One ``/api/input`` body (samples); how many were used."""
        return int(self._ask("inputs", body))

    def stop(self) -> None:
        stop_child(self.proc, self._conn, lock=self._lock)
