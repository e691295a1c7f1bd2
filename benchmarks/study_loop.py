"""Benchmark: the live study page driven by a recorded gamepad trace (issue 18's "the page
keeps the control loop at 1 kHz with a participant driving").

Starts ``vfkit study --live`` in this process (its own protocol: ``--trials`` practice
trials of ``--trial-s`` seconds, preset ``--preset``), opens the study page in headless
Chromium (Debian's, through playwright) with ``navigator.getGamepads`` stubbed to replay
``tests/data/gamepad_trace.json`` (a circle of the left stick; the demo benchmark's pinning:
the control loop on the last CPU, the browser on the others), runs the trials one after
another and prints, per trial and as medians over the trials: the control loop's rate
(steps/s over the trial), its late steps and skipped releases, the page's input sampling
rate and the input-to-command latency p50/p95 (from the page's sample time to the handle
written into the control loop's shared table; as logged in each trial's ``input``).

    python benchmarks/study_loop.py [--trials 5] [--trial-s 10] [--views]

``--views``: the page with its two 3D views (endoscope and overview, viser, software WebGL
on a machine without a GPU); by default the page without them (``?view=0``), as a
participant's second screen would show them.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from demo_loop import ARGS, CHROMIUM, _chromium_pids  # noqa: E402
from vfkit.userstudy.devices import GAMEPAD_TRACE_STUB  # noqa: E402

TRACE = Path(__file__).parent.parent / "tests" / "data" / "gamepad_trace.json"
STUB = GAMEPAD_TRACE_STUB
PROTOCOL = """
[study]
conditions = ["{preset}"]
practice_condition = "{preset}"
trials_per_condition = 1
practice_trials = {trials}
trial_timeout_s = {trial_s}
consent = "benchmark"
instructions = "benchmark"
open_question = "benchmark"
"""


def _wait(cond: object, timeout: float, what: str) -> None:
    t_end = time.time() + timeout
    while time.time() < t_end:
        if cond():  # type: ignore[operator]
            return
        time.sleep(0.05)
    raise RuntimeError(f"timed out waiting for {what}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=5, help="trials to run (default 5)")
    ap.add_argument("--trial-s", type=float, default=10.0, help="each trial's length [s] (default 10)")
    ap.add_argument("--preset", default="A3", help="the trials' preset (default A3)")
    ap.add_argument("--views", action="store_true", help="the page with its two 3D views")
    ap.add_argument("--dpr", type=float, default=None,
                    help="with --views: render them at this many device pixels per CSS pixel (?dpr=)")
    ap.add_argument("--no-pin", dest="pin", action="store_false",
                    help="do not pin the control loop to the last CPU and the browser to the others")
    ap.add_argument("--browser-all-cpus", action="store_true",
                    help="pin only the control loop: the browser may run on every CPU, the loop's too "
                         "(as on a participant's machine; the loop keeps its CPU when it has SCHED_FIFO)")
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    from vfkit.userstudy.live import StudyServer
    from vfkit.userstudy.protocol import load_protocol
    from vfkit.viz.control_process import OUT_TRIAL_STEPS

    cpus = sorted(os.sched_getaffinity(0))
    pin = args.pin and len(cpus) >= 2
    with tempfile.TemporaryDirectory() as tmp, socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
        s.close()
        proto = Path(tmp) / "bench.toml"
        proto.write_text(PROTOCOL.format(preset=args.preset, trials=args.trials, trial_s=args.trial_s))
        srv = StudyServer(Path(tmp) / "out", "P01", load_protocol(proto), port=port,
                          control_cpu=cpus[-1] if pin else None)
        srv.start()
        rows = []
        priority = ""
        try:
            with sync_playwright() as p:
                b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
                page = b.new_page(viewport={"width": 1500, "height": 800})
                page.add_init_script(STUB % TRACE.read_text())
                page.goto(f"http://127.0.0.1:{port}/" + ((f"?dpr={args.dpr}" if args.dpr else "") if args.views else "?view=0"),
                          wait_until="domcontentloaded")
                if pin and not args.browser_all_cpus:
                    for pid in _chromium_pids():
                        try:
                            os.sched_setaffinity(pid, set(cpus[:-1]))
                        except OSError:
                            pass
                page.locator("#agree").check()
                page.locator("#next").click()
                page.get_by_text("benchmark").first.wait_for(timeout=60000)
                page.locator("#next").click()
                for k in range(args.trials):
                    page.locator("#start").wait_for(timeout=120000)
                    index = srv.session.position
                    page.locator("#start").click()
                    page.evaluate("window.__vfkitTraceStart = performance.now()")
                    _wait(lambda: srv.running is not None, 60, "the trial running")
                    s0, t0 = srv.demo.stats, time.perf_counter()
                    _wait(lambda: srv.running is None or srv.table[OUT_TRIAL_STEPS] >= args.trial_s * 1e3 - 50,
                          args.trial_s * 10 + 60, "the trial's end")
                    s1, t1 = srv.demo.stats, time.perf_counter()
                    _wait(lambda i=index: srv.session.position == i + 1, 120, "the trial saved")
                    log = sorted((Path(tmp) / "out" / "P01" / "practice").glob(f"*_p{k + 1}.json"))[0]
                    meta = json.loads(log.read_text())
                    inp, display = meta["input"], meta.get("display", {})
                    steps = s1.steps - s0.steps
                    row = {"rate_hz": steps / (t1 - t0), "late": s1.late_steps - s0.late_steps,
                           "late_per_1000": 1e3 * (s1.late_steps - s0.late_steps) / max(steps, 1),
                           "skipped": s1.skipped - s0.skipped, "input_hz": inp["rate_hz"] or 0.0,
                           "p50_ms": inp["latency_ms_p50"], "p95_ms": inp["latency_ms_p95"]}
                    rows.append(row)
                    print(f"trial {k + 1}: loop {row['rate_hz']:.1f} steps/s, late {row['late']} "
                          f"({row['late_per_1000']:.2f} per 1,000), skipped {row['skipped']}; input "
                          f"{row['input_hz']:.0f} Hz, latency p50 {row['p50_ms']:.1f} ms, "
                          f"p95 {row['p95_ms']:.1f} ms", flush=True)
                    if k == 0:
                        print(f"  the page's display: {display}", flush=True)
                b.close()
            priority = srv.demo.stats.priority
            inp = getattr(srv, "input", None)  # the input process (vfkit.userstudy.input_process)
            if inp is not None:
                priority += f"; input process {inp.priority}"
        finally:
            srv.stop()
    med = {k: statistics.median(r[k] for r in rows) for k in rows[0]}
    print(f"median of {len(rows)} trials of {args.trial_s:g} s ({args.preset}, "
          f"{'with' if args.views else 'without'} the 3D views"
          f"{f' at dpr {args.dpr:g}' if args.views and args.dpr else ''}, {priority}): "
          f"loop {med['rate_hz']:.1f} steps/s, late {med['late_per_1000']:.2f} per 1,000, "
          f"skipped {med['skipped']:g}; input {med['input_hz']:.0f} Hz, "
          f"input-to-command latency p50 {med['p50_ms']:.1f} ms, p95 {med['p95_ms']:.1f} ms (target <= 50)")


if __name__ == "__main__":
    main()
