"""The served viewer in a real browser: Playwright drives Debian's chromium (headless, SwiftShader) to the
URL that `vantage replay --rerun serve` prints, and the screenshot's pixels must show the scene: the
occluders' grey in the 3D view, which a blank or still-loading viewer does not have."""
from __future__ import annotations

import json
import shutil
import time

import numpy as np
import pytest
from PIL import Image

from conftest import HEAVY, ROOT
from launch.process import ChildProcess, vantage_command
from launch.run import run
from viewer import palette

SCENARIO = ROOT / "scenarios" / "multi_target_3cams.yaml"
WORLD = (slice(40, 580), slice(0, 950))
"""Rows and columns of the 3D view in a 1280 x 800 window with the recording's layout."""
RENDER_S = 120.0


def _grey_share(path) -> float:
    """Share of the 3D view's pixels within 40 of the occluder grey."""
    pixels = np.asarray(Image.open(path).convert("RGB"))[WORLD].astype(float)
    return float((np.linalg.norm(pixels - np.array(palette.OCCLUDER, dtype=float), axis=2) < 40).mean())


@HEAVY
def test_the_served_recording_renders_in_chromium(tmp_path):
    chromium = shutil.which("chromium")
    if chromium is None:
        pytest.skip("Debian's chromium is not installed (make test installs it as root)")
    sync_playwright = pytest.importorskip("playwright.sync_api").sync_playwright
    assert run(str(SCENARIO), out=str(tmp_path / "out")) == 0
    assert json.loads((tmp_path / "out" / "result.json").read_text())["converged"]
    server = ChildProcess(vantage_command("replay", str(tmp_path / "out" / "trace.jsonl"), "--rerun", "serve"), "replay")
    try:
        url = server.wait_for("SERVING ", 120).split()[1]
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=chromium, args=[
                "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist"])
            try:
                page = browser.new_page(viewport={"width": 1280, "height": 800})
                page.goto(url)
                shot, share, deadline = tmp_path / "served.png", 0.0, time.monotonic() + RENDER_S
                while share < 0.01 and time.monotonic() < deadline:
                    page.wait_for_timeout(2000)  # the viewer renders on its own clock; nothing to wait on
                    page.screenshot(path=str(shot))
                    share = _grey_share(shot)
            finally:
                browser.close()
    finally:
        server.stop()
    assert share >= 0.01, f"the 3D view shows no scene after {RENDER_S:.0f} s ({share:.2%} occluder grey; {shot})"


def test_a_blank_page_fails_the_pixel_check(tmp_path):
    """The check can fail: a viewer that shows nothing yet (a white page) has no occluder grey."""
    blank = tmp_path / "blank.png"
    Image.new("RGB", (1280, 800), (255, 255, 255)).save(blank)
    assert _grey_share(blank) < 0.01
    assert _grey_share(ROOT / "docs" / "served.png") >= 0.01
