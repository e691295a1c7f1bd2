"""End to end: a whole live-study protocol driven in headless Chromium (Debian's, through
Playwright): consent, instructions, a practice trial, three conditions with a NASA-TLX form
after each, the open question, the trials driven by a recorded gamepad trace through a
stubbed ``navigator.getGamepads``, a reload in the middle of a trial; the files on disk are
the ones the analysis reads."""

from __future__ import annotations

import json
import socket
import time
from pathlib import Path

import numpy as np
import pytest

from vfkit.userstudy.devices import GAMEPAD_TRACE_STUB

pytestmark = [pytest.mark.browser, pytest.mark.slow]  # the control process, 5 trials of 5 s: ~1-3 min

CHROMIUM = "/usr/bin/chromium"
ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]
TRACE = Path(__file__).parent / "data" / "gamepad_trace.json"

if not Path(CHROMIUM).exists():
    pytest.skip(f"{CHROMIUM} is missing (apt-get install chromium)", allow_module_level=True)
playwright_api = pytest.importorskip("playwright.sync_api", reason="Playwright is not installed (pip install -e '.[browser]')")

PROTOCOL = """
[study]
conditions = ["A1", "A2", "A3"]
trials_per_condition = 1
practice_trials = 1
trial_timeout_s = 5.0
consent = "I agree to take part."
instructions = "Make two loops."
open_question = "What was hard?"
"""

STUB = GAMEPAD_TRACE_STUB


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def browser():
    with playwright_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield b
        b.close()


def _wait(cond, timeout=90.0, what=""):
    t_end = time.time() + timeout
    while time.time() < t_end:
        if cond():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def _trial(page, srv, *, reload_midway=False):
    index = srv.session.position
    page.locator("#start").click()
    page.evaluate("window.__vfkitTraceStart = performance.now()")
    if reload_midway:
        from vfkit.viz.control_process import OUT_TRIAL_STEPS

        _wait(lambda: srv.running is not None and srv.table[OUT_TRIAL_STEPS] > 500, 30, "the trial running")
        page.reload(wait_until="domcontentloaded")  # the trial in progress is lost, nothing else
        _wait(lambda: srv.running is None, 30, "the reloaded page stopping the trial")
        assert srv.session.position == index
        assert not srv.session.log_path(srv.session.current).with_suffix(".npz").exists()
        page.locator("#start").wait_for(timeout=30000)
        page.locator("#start").click()
        page.evaluate("window.__vfkitTraceStart = performance.now()")
    _wait(lambda: srv.session.position == index + 1, 60, "the trial saved")


def _tlx(page, level):
    page.locator("#next").wait_for(timeout=30000)
    page.evaluate(f"document.querySelectorAll('input[type=range]').forEach((r) => r.value = {level})")
    for i in range(15):
        page.locator(f"#pair{i} input").first.check()
    page.locator("#next").click()


def test_whole_protocol_in_the_browser(tmp_path, browser):
    from vfkit.userstudy.analysis import analyse
    from vfkit.userstudy.live import StudyServer
    from vfkit.userstudy.protocol import load_protocol

    (tmp_path / "p.toml").write_text(PROTOCOL)
    out = tmp_path / "out"
    srv = StudyServer(out, "P02", load_protocol(tmp_path / "p.toml"), port=_free_port())
    srv.start()
    try:
        page = browser.new_page(viewport={"width": 1200, "height": 800})
        page.add_init_script(STUB % TRACE.read_text())
        # without the 3D view: software WebGL here starves the page's 8 ms sampling timer
        page.goto(srv.url + "&view=0", wait_until="domcontentloaded")
        page.locator("#agree").check()
        page.locator("#next").click()
        _wait(lambda: srv.session.position == 1, 30, "consent")
        page.get_by_text("Make two loops.").wait_for(timeout=30000)
        page.locator("#next").click()
        _wait(lambda: srv.session.position == 2, 30, "instructions")
        page.locator("#start").wait_for(timeout=30000)
        _trial(page, srv)  # practice
        order = srv.session.state["order"]
        assert order == ["A2", "A3", "A1"]  # participant 2: the second Williams sequence
        for k, _cond in enumerate(order):
            page.locator("#start").wait_for(timeout=30000)
            _trial(page, srv, reload_midway=(k == 0))
            _tlx(page, 20 + 20 * k)
            _wait(lambda: srv.session.current["kind"] != "tlx", 30, "the TLX form saved")
        page.locator("#answer").fill("seeing depth")
        page.locator("#next").click()
        page.locator("#done").wait_for(timeout=30000)
        page.close()
    finally:
        srv.stop()
    state = json.loads((out / "P02" / "session.json").read_text())
    assert state["steps"][state["position"]]["kind"] == "done"
    logs = sorted(p.name for p in (out / "P02" / "logs").glob("*.npz"))
    assert logs == ["A1_P02_t1.npz", "A2_P02_t1.npz", "A3_P02_t1.npz"]
    for c in order:
        meta = json.loads((out / "P02" / "logs" / f"{c}_P02_t1.json").read_text())
        assert meta["operator"] == "P02" and meta["preset"]["name"] == c
        inp = meta["input"]
        print(c, inp, meta["loop"])
        assert inp["device"] == "gamepad" and inp["samples"] > 100, inp  # 5 s at 8 ms: 625 nominal
        assert inp["latency_ms_p95"] is not None and inp["rejected"] == 0
        # what the page reported of its display: Chromium's WebGL renderer here, no views
        disp = meta["display"]
        assert isinstance(disp["renderer"], str) and disp["renderer"] and disp["views"] is False
        assert isinstance(disp["software"], bool)
    # the trace moved R2's tooltip (a circle of the left stick)
    tip2 = np.load(out / "P02" / "logs" / "A2_P02_t1.npz")["tip2"]
    assert np.ptp(tip2, axis=0).max() > 2e-3
    res = analyse([out])
    assert res["participants"] == ["P02"] and res["trials"] == 3
    assert all(res["conditions"][c]["trials"] == 1 for c in order)
    assert res["workload"]["conditions"]["A2"]["raw"] == 20
    assert res["workload"]["conditions"]["A1"]["raw"] == 60
    assert res["answers"] == {"P02": "seeing depth"}


SPACEMOUSE_STUB = """
(() => {
  // synthesized SpaceMouse input reports (12-byte report 1: tx ty tz rx ry rz, int16 LE),
  // replayed every 8 ms once window.__vfkitHidStart is set: +x (device right) at 200/350
  window.__vfkitHidStart = null;
  setInterval(() => {
    if (window.__vfkitHidStart === null || !window.vfkitSpaceMouseReport) return;
    const d = new DataView(new ArrayBuffer(12));
    const t = performance.now() - window.__vfkitHidStart;
    d.setInt16(0, t < 3000 ? 200 : 0, true);
    window.vfkitSpaceMouseReport(1, d);
  }, 8);
})();
"""


def _moved_along(log: Path, axis: int) -> float:
    from vfkit.teleop import default_camera
    from vfkit.workspace import build_workspace

    R = default_camera(build_workspace().suture_site).R
    tip2 = np.load(log)["tip2"]
    return float((tip2[-1] - tip2[0]) @ R[:, axis])


def test_spacemouse_and_keyboard_paths(tmp_path, browser):
    from vfkit.userstudy.live import StudyServer
    from vfkit.userstudy.protocol import load_protocol

    (tmp_path / "p.toml").write_text(PROTOCOL.replace("practice_trials = 1", "practice_trials = 2"))
    out = tmp_path / "out"
    srv = StudyServer(out, "P01", load_protocol(tmp_path / "p.toml"), port=_free_port())
    srv.start()
    try:
        page = browser.new_page(viewport={"width": 1200, "height": 800})
        page.add_init_script(SPACEMOUSE_STUB)
        page.goto(srv.url + "&view=0", wait_until="domcontentloaded")
        page.locator("#agree").check()
        page.locator("#next").click()
        page.get_by_text("Make two loops.").wait_for(timeout=30000)
        page.locator("#next").click()
        page.locator("#start").wait_for(timeout=30000)
        page.select_option("#device", "spacemouse")
        page.locator("#start").click()
        page.evaluate("window.__vfkitHidStart = performance.now()")
        _wait(lambda: srv.session.position == 3, 60, "the SpaceMouse trial saved")
        page.locator("#start").wait_for(timeout=30000)
        page.select_option("#device", "keyboard")
        page.locator("#start").click()
        _wait(lambda: srv.running is not None, 30, "the keyboard trial running")
        page.keyboard.down("w")  # camera +y (image up) for 2 s
        page.wait_for_timeout(2000)
        page.keyboard.up("w")
        _wait(lambda: srv.session.position == 4, 60, "the keyboard trial saved")
        page.close()
        # the 3D views: no condition chooser; the page with its views has two viser clients,
        # one at the endoscope pose and one at the overview's
        from vfkit.viz.demo import OVERVIEW_CAMERA

        assert srv.demo._cond.visible is False and srv.demo._reset_button.visible is False
        view = browser.new_page(viewport={"width": 1200, "height": 600})
        view.goto(srv.url, wait_until="domcontentloaded")
        for where, pos in (("endoscope", srv.demo.camera.position), ("overview", OVERVIEW_CAMERA["position"])):
            _wait(lambda p=pos: any(np.allclose(c.camera.position, p, atol=1e-3)
                                    for c in srv.demo.server.get_clients().values()), 120, f"the {where} camera")
        st = json.loads(view.evaluate("fetch('/api/state', {headers: {'X-Vfkit-Token': TOKEN}}).then((r) => r.text())"))
        assert all(h is None or 0.0 <= h < 200.0 for h in st["heights_mm"]), st["heights_mm"]
        view.close()
    finally:
        srv.stop()
    p1, p2 = (out / "P01" / "practice" / f"A3_P01_p{i}" for i in (1, 2))
    m1 = json.loads(p1.with_suffix(".json").read_text())["input"]
    m2 = json.loads(p2.with_suffix(".json").read_text())["input"]
    assert m1["device"] == "spacemouse" and m1["samples"] > 100, m1
    assert m2["device"] == "keyboard" and m2["samples"] > 100, m2
    # R2's tooltip went along camera x with the SpaceMouse, along camera y with the W key
    assert _moved_along(p1.with_suffix(".npz"), 0) > 2e-3
    assert _moved_along(p2.with_suffix(".npz"), 1) > 2e-3
