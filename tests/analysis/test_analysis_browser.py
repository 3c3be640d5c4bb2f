"""The report page in real headless Chromium (Debian chromium + chromedriver): served from a
127.0.0.1 http.server, it loads without console errors, its four figures decode and are visible
in a screenshot; --pdf prints it."""

from __future__ import annotations

import functools
import http.server
import io
import shutil
import threading

import numpy as np
import pytest
from PIL import Image

from flatuav.analysis.browser import WebDriverSession, screenshot
from flatuav.cli import main


@pytest.fixture(scope="module")
def served(sitl_report, tmp_path_factory):
    root = tmp_path_factory.mktemp("served")
    shutil.copy(sitl_report[1].html, root / "report.html")
    (root / "broken.html").write_text(
        '<!DOCTYPE html><html><head><meta charset="utf-8"></head><body><p>x</p>'
        "<script>console.error('deliberate failure')</script></body></html>")
    handler_cls = type("Quiet", (http.server.SimpleHTTPRequestHandler,),
                       {"log_message": lambda *a: None})
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0),
                                             functools.partial(handler_cls, directory=str(root)))
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_address[1]}", root
    server.shutdown()
    server.server_close()


def _non_white_fraction(png: bytes, box: tuple[int, int, int, int] | None = None) -> float:
    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=int)
    if box is not None:
        x0, y0, x1, y1 = box
        img = img[y0:y1, x0:x1]
    return float(np.mean(np.any(img < 235, axis=2)))


def _colour_fraction(png: bytes, rgb: tuple[int, int, int],
                     box: tuple[int, int, int, int] | None = None) -> float:
    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=int)
    if box is not None:
        img = img[box[1]:box[3], box[0]:box[2]]
    return float(np.all(np.abs(img - rgb) < 40, axis=2).mean())


def test_page_loads_without_console_errors_and_shows_figures(served):
    base, _ = served
    with WebDriverSession(width=1200, height=1400) as wd:
        wd.get(f"{base}/broken.html")  # the check itself must see a console error
        assert any("deliberate failure" in e["message"] for e in wd.console_log()
                   if e["level"] == "SEVERE")
        wd.get(f"{base}/report.html")
        severe = [e for e in wd.console_log() if e["level"] in ("SEVERE", "WARNING")]
        assert severe == []
        images = wd.execute(
            "return Array.from(document.images).map(i => [i.complete, i.naturalWidth,"
            " i.naturalHeight, i.alt])")
        assert len(images) == 4
        assert all(done and w > 400 and h > 200 for done, w, h, _ in images)
        assert [alt for *_, alt in images] == ["fig16_attitude", "fig17_displacement",
                                               "fig18_speed", "fig19_trajectory"]
        for k in range(4):
            rect = wd.execute(
                "const i = document.images[arguments[0]]; i.scrollIntoView();"
                "const r = i.getBoundingClientRect(); return [r.left, r.top, r.right, r.bottom,"
                " window.devicePixelRatio]", k)
            shot = wd.screenshot_png()
            dpr = rect[4]
            box = tuple(int(round(v * dpr)) for v in rect[:4])
            box = (max(box[0], 0), max(box[1], 0), box[2], box[3])
            # the figure area is drawn (axes, traces, phase shading), not blank: a blank image
            # with its 1-px border scores < 0.01; and the flown trace's blue is in it
            assert _non_white_fraction(shot, box) > 0.02, f"figure {k} looks blank"
            assert _colour_fraction(shot, (31, 78, 156), box) > 5e-4, f"figure {k}: no trace"


def test_screenshot_flag_shows_figure_colours(served, tmp_path):
    base, _ = served
    png = screenshot(f"{base}/report.html", tmp_path / "shot.png", 1200, 2600).read_bytes()
    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=int)
    assert img.shape[:2] == (2600, 1200)
    assert _non_white_fraction(png) > 0.05
    assert _colour_fraction(png, (31, 78, 156)) > 3e-4  # the flown attitude traces are drawn


def test_pdf_is_printed(sample_data, tmp_path):
    log = sample_data / "ulog/roboto__test.ulg"
    pdf = tmp_path / "r.pdf"
    assert main(["report", str(log), "-o", str(tmp_path / "r.html"), "--pdf", str(pdf)]) == 0
    data = pdf.read_bytes()
    assert data[:5] == b"%PDF-" and len(data) > 20_000
    assert data.count(b"/Type /Page") + data.count(b"/Type/Page") >= 2
