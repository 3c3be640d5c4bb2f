"""Headless Chromium for the report: PDF printing, screenshots, and console-error capture."""

from __future__ import annotations

import base64
import json
import os
import shutil
import socket
import subprocess
import tempfile
import time
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

from flatuav.errors import InputError

QUIET_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
               "--disable-background-networking", "--disable-component-update", "--disable-sync",
               "--disable-dev-shm-usage", "--hide-scrollbars", "--mute-audio")  # fmt: skip


def find_chromium() -> str:
    """Path of the Chromium binary (``FLATUAV_CHROMIUM``, ``chromium``, ``chromium-browser``).

    Notes
    -----
    Debian's ``/usr/bin/chromium`` and ``/usr/bin/chromedriver`` (packages ``chromium``,
    ``chromium-driver``). Every run gets a fresh ``--user-data-dir`` and the flags that keep Chromium
    off the network.
    """
    for cand in (os.environ.get("FLATUAV_CHROMIUM"), "chromium", "chromium-browser",
                 "google-chrome"):
        if cand and shutil.which(cand):
            return shutil.which(cand)  # type: ignore[return-value]
    raise InputError("chromium: not found (install the Debian package 'chromium' or set "
                     "FLATUAV_CHROMIUM)")


def _run_chromium(args: list[str], timeout_s: float, pass_fds: tuple[int, ...] = ()) -> subprocess.CompletedProcess:
    with tempfile.TemporaryDirectory(prefix="flatuav-chromium-") as profile:
        cmd = [find_chromium(), *QUIET_FLAGS, f"--user-data-dir={profile}", *args]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s,
                              check=False, pass_fds=pass_fds)


def print_pdf(html_path: str | Path, pdf_path: str | Path, timeout_s: float = 90.0) -> Path:
    """Print an HTML file to PDF with headless Chromium (``--print-to-pdf``)."""
    html_path, pdf_path = Path(html_path).resolve(), Path(pdf_path).resolve()
    pdf_path.parent.mkdir(parents=True, exist_ok=True)
    if pdf_path.exists():
        pdf_path.unlink()
    from flatuav.outputs import through_pipe

    # through a pipe this process writes into the file: on a full disk Chromium logs "Failed to
    # write file" and exits 0 with the PDF cut short; here the write fails, naming the file
    with through_pipe(pdf_path) as sink:
        proc = _run_chromium(["--no-pdf-header-footer", f"--print-to-pdf={sink}",
                              html_path.as_uri()], timeout_s, pass_fds=(sink.fd,))
    if not pdf_path.is_file() or pdf_path.stat().st_size == 0:
        tail = (proc.stderr or "").strip().splitlines()[-1:] or ["no output"]
        raise InputError(f"{pdf_path}: chromium did not write the PDF ({tail[0]})")
    return pdf_path


def screenshot(url: str, png_path: str | Path, width: int = 1200, height: int = 3000,
               timeout_s: float = 90.0) -> Path:
    """Screenshot ``url`` (file:// or http://127.0.0.1) to a PNG of the given window size."""
    png_path = Path(png_path).resolve()
    if png_path.exists():
        png_path.unlink()
    _run_chromium([f"--screenshot={png_path}", f"--window-size={width},{height}", url], timeout_s)
    if not png_path.is_file():
        raise InputError(f"{png_path}: chromium did not write the screenshot")
    return png_path


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class WebDriverSession:
    """chromedriver + one headless Chromium session; a context manager.

    Notes
    -----
    A minimal W3C WebDriver client over HTTP (urllib, 127.0.0.1 only) used to load a page and read
    its console log (chromedriver's ``goog:loggingPrefs`` + ``POST /session/{id}/se/log``).

    Examples
    --------
    >>> with WebDriverSession() as wd:  # doctest: +SKIP
    ...     wd.get("file:///tmp/report.html")
    ...     errors = [e for e in wd.console_log() if e["level"] == "SEVERE"]
    """

    def __init__(self, chromedriver: str = "chromedriver", width: int = 1200, height: int = 1600):
        driver = shutil.which(chromedriver) or chromedriver
        self.port = _free_port()
        self._profile = tempfile.mkdtemp(prefix="flatuav-webdriver-")
        self._proc = subprocess.Popen([driver, f"--port={self.port}"], stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL)
        self.base = f"http://127.0.0.1:{self.port}"
        self._wait_ready()
        caps = {"capabilities": {"alwaysMatch": {
            "browserName": "chrome",
            "goog:chromeOptions": {"binary": find_chromium(), "args": [
                *QUIET_FLAGS, f"--user-data-dir={self._profile}", f"--window-size={width},{height}"]},
            "goog:loggingPrefs": {"browser": "ALL"},
        }}}
        try:
            self.session_id = self._call("POST", "/session", caps)["sessionId"]
        except Exception:
            self.close()
            raise

    def _wait_ready(self, timeout_s: float = 20.0) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                if self._call("GET", "/status").get("ready"):
                    return
            except (OSError, urllib.error.URLError):
                pass
            time.sleep(0.1)
        self.close()
        raise RuntimeError("chromedriver did not become ready")

    def _call(self, method: str, path: str, body: dict | None = None, timeout_s: float = 60) -> Any:
        data = json.dumps(body).encode() if body is not None else None
        req = urllib.request.Request(self.base + path, data=data, method=method,
                                     headers={"Content-Type": "application/json"})
        try:
            with urllib.request.urlopen(req, timeout=timeout_s) as resp:
                return json.loads(resp.read() or b"{}").get("value", {})
        except urllib.error.HTTPError as exc:
            detail = json.loads(exc.read() or b"{}").get("value", {})
            raise RuntimeError(f"webdriver {method} {path}: {detail.get('message', exc)}") from None

    def get(self, url: str) -> None:
        """Load ``url`` and wait for the document to be complete (up to 180 s: a report page of a
        few MB took over 60 s in Chromium on 2 cores at load 14)."""
        self._call("POST", f"/session/{self.session_id}/url", {"url": url}, timeout_s=180)
        for _ in range(100):
            if self.execute("return document.readyState") == "complete":
                return
            time.sleep(0.05)

    def execute(self, script: str, *args: Any) -> Any:
        """Run synchronous JavaScript in the page and return its result."""
        return self._call("POST", f"/session/{self.session_id}/execute/sync",
                          {"script": script, "args": list(args)})

    def console_log(self) -> list[dict[str, Any]]:
        """Browser console entries since the last call (dicts with level, message, source)."""
        return self._call("POST", f"/session/{self.session_id}/se/log", {"type": "browser"})

    def screenshot_png(self) -> bytes:
        """PNG of the current viewport."""
        return base64.b64decode(self._call("GET", f"/session/{self.session_id}/screenshot"))

    def close(self) -> None:
        """End the session, stop chromedriver, remove the profile."""
        try:
            if getattr(self, "session_id", None):
                self._call("DELETE", f"/session/{self.session_id}", timeout_s=20)
        except Exception:  # noqa: BLE001 - best effort on shutdown
            pass
        if self._proc.poll() is None:
            self._proc.terminate()
            try:
                self._proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self._proc.kill()
        shutil.rmtree(self._profile, ignore_errors=True)

    def __enter__(self) -> WebDriverSession:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
