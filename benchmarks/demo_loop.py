"""Benchmark: the browser demo's 1 kHz control loop while a page is connected.

Starts ``vfkit demo`` (A3) in this process, opens the page in headless Chromium (Debian's,
through playwright; its software WebGL takes a whole CPU here, so by default the browser is
pinned to the other CPUs and the control loop to the last one, as ``vfkit demo --control-cpu``
does), moves R2's master from the page now and then, and after ``--seconds``
prints the loop's rate, its late steps per 1,000 and the skipped releases, with the
warm-up time (the controller runs off the clock before the loop starts).

    python benchmarks/demo_loop.py [--seconds 60]
"""

from __future__ import annotations

import argparse
import os
import socket
import time

CHROMIUM = "/usr/bin/chromium"
ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]


def _chromium_pids() -> list[int]:
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/comm") as f:
                    if f.read().strip() in ("chromium", "chrome", "headless_shell"):
                        out.append(int(d))
            except OSError:
                pass
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="how long to measure with the page open [s] (default 60)")
    ap.add_argument("--settle-s", type=float, default=3.0, help="wait after the page loads before measuring [s] (default 3)")
    ap.add_argument("--no-pin", dest="pin", action="store_false",
                    help="do not pin the control loop to the last CPU and the browser to the others")
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    from vfkit.viz.demo import DemoServer

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    cpus = sorted(os.sched_getaffinity(0))
    pin = args.pin and len(cpus) >= 2
    srv = DemoServer(host="127.0.0.1", port=port, preset="A3", control_cpu=cpus[-1] if pin else None)
    srv.start()
    try:
        with sync_playwright() as p:
            b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
            page = b.new_page(viewport={"width": 960, "height": 600})
            page.goto(f"http://127.0.0.1:{port}", wait_until="domcontentloaded")
            if pin:  # the browser (software WebGL here) on the other CPUs, the loop on its own
                for pid in _chromium_pids():
                    try:
                        os.sched_setaffinity(pid, set(cpus[:-1]))
                    except OSError:
                        pass
            page.locator("xpath=//*[text()='F2 (N)']/following::input[1]").wait_for(timeout=60000)
            page.wait_for_timeout(args.settle_s * 1000)  # the scene's first transfer
            b0 = srv.stats
            s0 = (b0.steps, b0.late_steps, b0.skipped, time.perf_counter())
            box = page.locator("xpath=//*[text()='R2 offset (mm)']/following::input[3]")
            t_end = time.time() + args.seconds
            k = 0
            while time.time() < t_end:
                box.fill(f"{(k % 5) * 4:g}")
                box.press("Tab")
                k += 1
                page.wait_for_timeout(1000)
            st = srv.stats
            steps = st.steps - s0[0]
            wall = time.perf_counter() - s0[3]
            late = st.late_steps - s0[1]
            print(f"demo loop with a page connected, {wall:.1f} s: {steps} steps = {steps / wall:.1f} Hz; "
                  f"late {late} ({1e3 * late / max(steps, 1):.3f} per 1,000; target < 1); "
                  f"skipped releases {st.skipped - s0[2]}; longest step {st.max_step_s * 1e6:.0f} us; "
                  f"warm-up {st.warm_up_s:.2f} s off the clock; {st.priority}")
            print(f"late steps by cause: overrun {st.late_overrun - b0.late_overrun} (the step needed more "
                  f"CPU time than the period), wake-up/descheduled {st.late_wake - b0.late_wake} "
                  "(not scheduled in time)")
            b.close()
    finally:
        srv.stop()


if __name__ == "__main__":
    main()
