"""A headless Chromium driven over the DevTools protocol, to test pages as a reader sees them.

Debian's ``chromium`` (``make setup`` installs it) is started with a fresh profile, no
sandbox (tests run as root), WebGL on SwiftShader (no GPU here) and every background
service off, so the only requests are the page's own. ``websocket-client`` speaks the
protocol; what a test needs is here: open a ``file://`` page, record every request and
console error, evaluate JavaScript, take a screenshot.
"""

from __future__ import annotations

import base64
import contextlib
import io
import itertools
import json
import shutil
import subprocess
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
FLAGS = (
    "--headless",
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-gpu-compositing",  # WebGL on SwiftShader, the page composited on the CPU: 2x faster
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--no-default-browser-check",
    "--disable-extensions",
    "--hide-scrollbars",
    "--mute-audio",
)


def available() -> bool:
    return Path(CHROMIUM).exists()


@dataclass
class PageLog:
    """What the page did: every request's URL, console errors and uncaught exceptions."""

    requests: list[str] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)


class Browser:
    """One Chromium process and one tab, talked to over its DevTools websocket."""

    def __init__(self, width: int = 1400, height: int = 1000) -> None:
        import websocket

        self._profile = Path(tempfile.mkdtemp(prefix="luojia-chromium-"))
        self.proc = subprocess.Popen(
            [
                CHROMIUM,
                *FLAGS,
                f"--user-data-dir={self._profile}",
                "--remote-debugging-port=0",
                f"--window-size={width},{height}",
                "about:blank",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        port = self._wait_port()
        url = self._page_socket(port)
        self.ws = websocket.create_connection(url, timeout=60, suppress_origin=True)
        self._ids = itertools.count(1)
        self.log = PageLog()
        for domain in ("Page", "Runtime", "Network", "Log"):
            self.call(f"{domain}.enable")
        self.call(
            "Emulation.setDeviceMetricsOverride",
            width=width,
            height=height,
            deviceScaleFactor=1,
            mobile=False,
        )

    def _wait_port(self) -> int:
        """The DevTools port Chromium picked (it writes it into the profile)."""
        marker = self._profile / "DevToolsActivePort"
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            if marker.exists() and marker.read_text().strip():
                return int(marker.read_text().split()[0])
            if self.proc.poll() is not None:
                raise RuntimeError(f"chromium exited with {self.proc.returncode}")
            time.sleep(0.05)
        raise RuntimeError("chromium did not open its DevTools port")

    @staticmethod
    def _page_socket(port: int) -> str:
        from urllib.request import urlopen

        deadline = time.monotonic() + 10
        while True:
            with urlopen(f"http://127.0.0.1:{port}/json/list") as fh:
                targets = json.load(fh)
            pages = [t for t in targets if t.get("type") == "page"]
            if pages:
                return str(pages[0]["webSocketDebuggerUrl"])
            if time.monotonic() > deadline:
                raise RuntimeError("chromium has no page target")
            time.sleep(0.05)

    # -- protocol ---------------------------------------------------------------------------
    def call(self, method: str, **params: Any) -> dict[str, Any]:
        """Send a command and return its result; events that arrive meanwhile are logged."""
        ident = next(self._ids)
        self.ws.send(json.dumps({"id": ident, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv())
            if msg.get("id") == ident:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return dict(msg.get("result", {}))
            self._event(msg)

    def _event(self, msg: dict[str, Any]) -> None:
        method, p = msg.get("method"), msg.get("params", {})
        if method == "Network.requestWillBeSent":
            self.log.requests.append(p["request"]["url"])
        elif method == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
            self.log.errors.append(" ".join(str(a.get("value", a)) for a in p.get("args", [])))
        elif method == "Runtime.exceptionThrown":
            d = p.get("exceptionDetails", {})
            self.log.errors.append(str(d.get("exception", {}).get("description") or d))
        elif method == "Log.entryAdded" and p["entry"].get("level") == "error":
            self.log.errors.append(f"{p['entry'].get('source')}: {p['entry'].get('text')}")

    def pump(self, seconds: float) -> None:
        """Read events for ``seconds`` (late console errors, late requests)."""
        self.ws.settimeout(0.1)
        deadline = time.monotonic() + seconds
        try:
            while time.monotonic() < deadline:
                with contextlib.suppress(Exception):
                    self._event(json.loads(self.ws.recv()))
        finally:
            self.ws.settimeout(60)

    # -- what tests use ---------------------------------------------------------------------
    def open(self, path: Path, ready: str = "document.body && document.body.dataset.ready") -> None:
        """Load a file and wait (at most 60 s) until the JavaScript ``ready`` is true."""
        self.log = PageLog()
        self.call("Page.navigate", url=path.resolve().as_uri())
        deadline = time.monotonic() + 60
        while not self.eval(f"!!({ready})"):
            if time.monotonic() > deadline:
                raise TimeoutError(f"{path.name}: the page did not finish drawing")
            self.pump(0.2)

    def eval(self, expression: str) -> Any:
        res = self.call("Runtime.evaluate", expression=expression, returnByValue=True)
        if "exceptionDetails" in res:
            raise RuntimeError(f"{expression}: {res['exceptionDetails']}")
        return res["result"].get("value")

    def screenshot(self, element_id: str | None = None) -> tuple[np.ndarray, bytes]:
        """RGB pixels (and the PNG) of the element (page coordinates) or of the viewport."""
        from PIL import Image

        params: dict[str, Any] = {"format": "png"}
        if element_id is not None:
            rect = self.eval(
                f"(function(){{window.scrollTo(0,0);"
                f"var e=document.getElementById({json.dumps(element_id)});"
                "var r=e.getBoundingClientRect();"
                "return [r.x+window.scrollX,r.y+window.scrollY,r.width,r.height];})()"
            )
            self.pump(0.3)
            x, y, w, h = rect
            params["clip"] = {"x": x, "y": y, "width": w, "height": h, "scale": 1}
            params["captureBeyondViewport"] = True
        png = base64.b64decode(self.call("Page.captureScreenshot", **params)["data"])
        pixels = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))
        return pixels, png

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.ws.close()
        self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        shutil.rmtree(self._profile, ignore_errors=True)


@contextlib.contextmanager
def browser() -> Iterator[Browser]:
    b = Browser()
    try:
        yield b
    finally:
        b.close()


def local_only(urls: list[str]) -> list[str]:
    """The requests that left the file (anything but file: and data: URLs)."""
    return [u for u in urls if not u.startswith(("file:", "data:", "blob:"))]
