"""The browser looks at the figures of report.html: the four stack colours in the Fig. 2 panel as displayed,
a caption for every image; the screenshots are kept as test artifacts."""

from __future__ import annotations

import base64

import matplotlib.colors as mcolors
import matplotlib.image as mpimg
import numpy as np
import pytest

from uamtool.report.html import build_report

from .chromium import ARTIFACTS, Chromium, find_chromium

#: The paper's Fig. 2 colours (magenta, red, green, blue), as the report draws them.
STACKS = {"1": "#d62ad6", "2": "#d62728", "3": "#2ca02c", "4": "#1f5fd6"}


def _hue(rgb: np.ndarray) -> np.ndarray:
    return mcolors.rgb_to_hsv(np.clip(rgb, 0, 1))


@pytest.mark.slow
def test_the_browser_shows_every_stack_colour_in_fig2_and_a_caption_under_every_image(stack_all, tmp_path):
    binary = find_chromium()
    if binary is None:
        pytest.skip("chromium not found on PATH (apt-get install -y chromium, see dev.sh setup_os)")
    rep = build_report([stack_all], tmp_path / "report")
    with Chromium(binary) as browser:
        browser.open(rep.html.resolve().as_uri())
        browser.call("Emulation.setDeviceMetricsOverride",
                     {"width": 1200, "height": 900, "deviceScaleFactor": 1, "mobile": False}, session=True)
        figures = browser.evaluate(
            "Array.from(document.images).map(i => { const f = i.closest('figure');"
            " const c = f ? f.querySelector('figcaption') : null;"
            " return {name: i.dataset.name, alt: i.alt, caption: c ? c.textContent.trim() : '',"
            " ok: i.complete && i.naturalWidth > 0}; })")
        box = browser.evaluate(
            "(() => { const i = document.querySelector('img[data-name=\"section6_task_errors\"]');"
            " i.scrollIntoView(); const r = i.getBoundingClientRect();"
            " return {x: r.left + window.scrollX, y: r.top + window.scrollY, w: r.width, h: r.height}; })()")
        shot = browser.call("Page.captureScreenshot", {
            "format": "png", "captureBeyondViewport": True,
            "clip": {"x": box["x"], "y": box["y"], "width": box["w"], "height": box["h"], "scale": 1}},
            session=True)
        panel_png = ARTIFACTS / "report_fig2_panel.png"
        panel_png.parent.mkdir(parents=True, exist_ok=True)
        panel_png.write_bytes(base64.b64decode(shot["data"]))
        browser.screenshot(ARTIFACTS / "report_figures_page.png")
        errors = browser.errors()
    assert errors == []
    assert figures and all(f["ok"] for f in figures), figures
    for f in figures:  # every image has a caption that says what it shows, and the same text as its alt
        assert len(f["caption"]) > 30 and f["alt"] == f["caption"], f
    px = mpimg.imread(panel_png)[..., :3]
    assert px.shape[1] > 500, px.shape  # the panel as laid out, not a thumbnail
    flat = px.reshape(-1, 3)
    for stack, colour in STACKS.items():
        rgb = np.array(mcolors.to_rgb(colour))
        n = int((np.abs(flat - rgb).max(axis=1) < 0.16).sum())
        assert n > 150, (stack, colour, n)
    # and nothing else saturated that could be mistaken for a fifth series
    hsv = _hue(flat)
    vivid = flat[(hsv[:, 1] > 0.6) & (hsv[:, 2] > 0.6)]
    near = np.min([np.abs(vivid - np.array(mcolors.to_rgb(c))).max(axis=1) for c in STACKS.values()], axis=0)
    assert (near < 0.25).mean() > 0.95
