"""The demo's 3D scene under software WebGL: a dark background and fixed
lights, not viser's environment lighting, which washed it out to faint grey on white."""

from __future__ import annotations

import socket
import time
from pathlib import Path

import numpy as np
import pytest

# slow: a browser start and a software-rendered scene (about 16 s); the demo tests cover the page in CI
pytestmark = [pytest.mark.browser, pytest.mark.slow]

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless=new", "--no-sandbox", "--disable-gpu", "--use-gl=swiftshader",
        "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run"]

if not Path(CHROMIUM).exists():
    pytest.skip(f"{CHROMIUM} is missing (apt-get install chromium)", allow_module_level=True)
playwright_api = pytest.importorskip("playwright.sync_api", reason="Playwright is not installed (pip install -e '.[browser]')")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_scene_is_dark_with_bright_instruments(tmp_path: Path) -> None:
    from PIL import Image

    from vfkit.presets import get_preset
    from vfkit.sim.loop import TrialSpec, run_trial
    from vfkit.sim.operators import naive_profiles
    from vfkit.viz.demo import DemoServer

    run_trial(TrialSpec(preset=get_preset("A3"), profile=naive_profiles(1)[0], seed=1, timeout_s=0.5,
                        log_path=str(tmp_path / "a3")))
    srv = DemoServer(host="127.0.0.1", port=_free_port(), preset="A3", replay=tmp_path / "a3.npz")
    srv.start()
    shot = tmp_path / "demo_scene.png"  # kept in pytest's temporary folder
    try:
        with playwright_api.sync_playwright() as p:
            b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
            page = b.new_page(viewport={"width": 1100, "height": 700})
            page.goto(f"http://127.0.0.1:{srv.port}", wait_until="domcontentloaded")
            page.locator("xpath=//*[text()='F2 (N)']/following::input[1]").wait_for(timeout=90000)
            time.sleep(8.0)  # the meshes arrive and software WebGL draws them
            page.screenshot(path=str(shot))
            b.close()
    finally:
        srv.stop()
    img = np.asarray(Image.open(shot).convert("L"), dtype=float)
    h, w = img.shape
    floor = img[int(0.75 * h):, int(0.1 * w):int(0.6 * w)]  # background and grid below the thorax
    assert floor.mean() < 80.0, floor.mean()  # was ~240: grey grid on white
    # the instruments and anatomy stand out: some pixels far brighter than the background
    scene = img[int(0.3 * h):int(0.6 * h), int(0.1 * w):int(0.65 * w)]
    assert np.percentile(scene, 99.5) - np.median(scene) > 100.0
