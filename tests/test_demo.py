"""End to end: the viser demo driven through headless Chromium (Debian's, via playwright)."""

from __future__ import annotations

import socket
import time
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.browser

CHROMIUM = "/usr/bin/chromium"
ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]

if not Path(CHROMIUM).exists():
    pytest.skip(f"{CHROMIUM} is missing (apt-get install chromium)", allow_module_level=True)
playwright_api = pytest.importorskip("playwright.sync_api", reason="Playwright is not installed (pip install -e '.[browser]')")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def server():
    from vfkit.viz.demo import DemoServer

    srv = DemoServer(host="127.0.0.1", port=_free_port(), preset="A3")
    srv.start()
    yield srv
    srv.stop()


@pytest.fixture(scope="module")
def browser():
    with playwright_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield b
        b.close()


def _open(browser, server):
    page = browser.new_page(viewport={"width": 960, "height": 600})
    page.goto(server.url, wait_until="domcontentloaded")  # the token in its path (vfkit.web)
    _readout(page, "F2 (N)").wait_for(timeout=90000)  # generous: CI machines are loaded
    return page


def _readout(page, label: str):
    return page.locator(f"xpath=//*[text()='{label}']/following::input[1]")


def _set_offset(page, arm: int, axis: int, value_mm: float) -> None:
    box = page.locator(f"xpath=//*[text()='R{arm} offset (mm)']/following::input[{axis + 1}]")
    box.fill(f"{value_mm:g}")
    box.press("Tab")


def _shaft_distance(server) -> float:
    from vfkit.viz.overlay import shaft_closest_points

    with server.lock:
        q = server.q.copy()
    s1, s2 = server.ws.robots[0].state(q[:6]), server.ws.robots[1].state(q[6:])
    return shaft_closest_points(s1, s2)[0]


def test_drive_r2_master_from_the_page(server, browser, tmp_path):
    page = _open(browser, server)
    tip0 = server.readout.tips[1].copy()
    f2_before = _readout(page, "F2 (N)").input_value()
    _set_offset(page, 2, 2, 20.0)  # master R2 up 20 mm -> R2's tooltip up ~10 mm
    deadline = time.time() + 60.0  # conditions, not clocks: wait for the motion
    while time.time() < deadline and server.readout.tips[1][2] - tip0[2] < 0.008:
        time.sleep(0.1)
    moved = server.readout.tips[1] - tip0
    assert moved[2] > 0.008, moved  # up, about half of the master's 20 mm
    assert abs(moved[2]) > 2 * max(abs(moved[0]), abs(moved[1])), moved
    # the guidance force (R2 is now off the guide cylinder) shows on the page
    deadline = time.time() + 60.0
    while time.time() < deadline and _readout(page, "F2 (N)").input_value() == f2_before:
        time.sleep(0.1)
    assert _readout(page, "F2 (N)").input_value() != f2_before
    assert float(_readout(page, "F2 (N)").input_value()) > 0.05

    # push R2's master through R1's shaft: the shafts never come closer than r_min
    r_min = server.preset.r_min_m
    _set_offset(page, 2, 2, 0.0)
    _set_offset(page, 2, 0, -90.0)
    closest = np.inf
    t_end = time.time() + 60.0
    settled = None
    while time.time() < t_end:  # until the push has reached the shaft and held there 1 s
        closest = min(closest, _shaft_distance(server))
        if closest < r_min + 0.5e-3 and settled is None:
            settled = time.time()
        if settled is not None and time.time() - settled > 1.0:
            break
        time.sleep(0.02)
    assert closest >= r_min - 1e-6, closest
    # the push really happened: the master went 90 mm toward R1, R2's tooltip was stopped
    assert server.handle_pos[1][0] - server.handle_home[1][0] == pytest.approx(-0.09)
    assert closest < r_min + 0.5e-3, closest
    assert server.readout.status == "optimal"
    deadline = time.time() + 30.0
    while time.time() < deadline and float(_readout(page, "F2 (N)").input_value()) <= 0.1:
        time.sleep(0.1)
    assert float(_readout(page, "F2 (N)").input_value()) > 0.1  # the fixture is felt
    page.wait_for_timeout(300)
    page.screenshot(path=str(tmp_path / "demo_push.png"))  # kept in pytest's temporary folder
    # the control loop is alive and advancing (its rate is measured in benchmarks/demo_loop.py,
    # not asserted here: a loaded CI machine is not a real-time one)
    steps = server.stats.steps
    deadline = time.time() + 5.0
    while time.time() < deadline and server.stats.steps <= steps:
        time.sleep(0.05)
    assert server.stats.steps > steps
    page.close()


def test_second_tab_does_not_break_the_first(server, browser, tmp_path):
    a = _open(browser, server)
    b = _open(browser, server)
    _set_offset(b, 1, 1, 5.0)
    time.sleep(0.5)
    b.close()
    loop_before = _readout(a, "loop").input_value()
    deadline = time.time() + 60.0
    while time.time() < deadline and _readout(a, "loop").input_value() == loop_before:
        time.sleep(0.1)
    assert _readout(a, "loop").input_value() != loop_before  # tab A still gets updates
    home = server.handle_home[0].copy()
    _set_offset(a, 1, 1, 0.0)
    deadline = time.time() + 60.0
    while time.time() < deadline and np.linalg.norm(server.handle_pos[0] - home) > 1e-9:
        time.sleep(0.05)
    assert np.linalg.norm(server.handle_pos[0] - home) < 1e-9  # and still drives the demo
    a.screenshot(path=str(tmp_path / "demo_tab_a.png"))
    a.close()
