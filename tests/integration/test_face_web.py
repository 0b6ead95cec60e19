"""The web display: its routes, and a real browser watching the face process live.

The browser test drives Debian's headless Chromium through the DevTools protocol over a
small websocket client written here with the standard library (one connection, text
frames only), so that it needs no extra package.
"""

from __future__ import annotations

import base64
import contextlib
import http.client
import json
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from urllib.parse import urlparse
from urllib.request import urlopen

import cv2
import numpy as np
import pytest

from placemate.drivers.face import WebDisplayConfig, make_display
from placemate.processes.face.compose import SCREEN, Composer
from placemate.processes.face.state import DisplayState
from placemate.runtime.messages import Scene
from tests.support.beliefs import belief_msg, hottest_box, inside, peaked, scene
from tests.support.harness import System, free_port

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


# --- the driver alone ---


def frame_of(value: int) -> np.ndarray:
    return np.full((60, 80, 3), value, dtype=np.uint8)


@pytest.fixture
def web(tmp_path: Path) -> Iterator[Any]:
    display = make_display(WebDisplayConfig(port=0), run_dir=tmp_path, name="face")
    try:
        yield display
    finally:
        display.close()


def decode_jpeg(data: bytes) -> np.ndarray:
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    assert img is not None, "not a JPEG"
    return img


def read_part(resp: http.client.HTTPResponse) -> bytes:
    """One JPEG part of an MJPEG stream (after its boundary line)."""
    headers: dict[str, str] = {}
    while True:
        line = resp.readline().strip()
        if not line:
            if headers:
                break
            continue
        if b":" in line:
            k, v = line.decode().split(":", 1)
            headers[k.strip().lower()] = v.strip()
    body = resp.read(int(headers["content-length"]))
    resp.readline()  # the CRLF after the part
    return body


@pytest.mark.timeout(20)
def test_the_address_file_and_the_routes(web: Any, tmp_path: Path) -> None:
    url = (tmp_path / "face.url").read_text().strip()
    assert url == web.url and urlparse(url).hostname == "127.0.0.1" and urlparse(url).port
    page = urlopen(url, timeout=5).read().decode()
    assert "/stream.mjpg" in page and "EventSource" in page
    with pytest.raises(Exception, match="503"):
        urlopen(url + "frame.jpg", timeout=5)
    web.show(frame_of(10), {"trial": 2, "step": 5, "question": "here?"})
    img = decode_jpeg(urlopen(url + "frame.jpg", timeout=5).read())
    assert img.shape == (60, 80, 3) and abs(int(img.mean()) - 10) <= 2
    status = json.loads(urlopen(url + "status.json", timeout=5).read())
    assert status["step"] == 5 and status["question"] == "here?" and status["boot"] == web.hub.boot


@pytest.mark.timeout(20)
def test_the_stream_pushes_each_new_frame(web: Any) -> None:
    web.show(frame_of(40), {})
    u = urlparse(web.url)
    conn = http.client.HTTPConnection(u.hostname, u.port, timeout=5)
    conn.request("GET", "/stream.mjpg")
    resp = conn.getresponse()
    assert resp.getheader("Content-Type", "").startswith("multipart/x-mixed-replace")
    first = decode_jpeg(read_part(resp))
    web.show(frame_of(200), {})
    second = decode_jpeg(read_part(resp))
    assert abs(int(first.mean()) - 40) <= 2 and abs(int(second.mean()) - 200) <= 2
    conn.close()


@pytest.mark.timeout(20)
def test_events_carry_the_status(web: Any) -> None:
    u = urlparse(web.url)
    conn = http.client.HTTPConnection(u.hostname, u.port, timeout=5)
    conn.request("GET", "/events")
    resp = conn.getresponse()
    assert resp.getheader("Content-Type") == "text/event-stream"
    web.show(frame_of(1), {"trial": 9, "action": "hover [1, 2]"})
    while True:
        line = resp.readline().decode().strip()
        if line.startswith("data:") and json.loads(line[5:]).get("trial") == 9:
            assert json.loads(line[5:])["action"] == "hover [1, 2]"
            break
    conn.close()


def test_a_taken_port_is_a_clear_error(tmp_path: Path) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        with pytest.raises(OSError, match="port"):
            make_display(WebDisplayConfig(port=s.getsockname()[1]), run_dir=tmp_path)


@pytest.mark.parametrize("field, value", [("port", 70000), ("jpeg_quality", 5), ("bind", "")])
def test_bad_web_config_names_the_field(field: str, value: Any) -> None:
    with pytest.raises(ValueError, match=field):
        WebDisplayConfig(**{field: value})


# --- a real browser ---


class DevTools:
    """The DevTools protocol over one websocket (RFC 6455, client side, text frames)."""

    def __init__(self, ws_url: str, timeout: float = 10.0) -> None:
        u = urlparse(ws_url)
        self.sock = socket.create_connection((u.hostname, u.port), timeout=timeout)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall((f"GET {u.path} HTTP/1.1\r\nHost: {u.hostname}:{u.port}\r\nUpgrade: websocket\r\n"
                           f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
                           "Sec-WebSocket-Version: 13\r\n\r\n").encode())
        head = b""
        while b"\r\n\r\n" not in head:
            head += self.sock.recv(1)
        assert b" 101 " in head.split(b"\r\n")[0], head
        self._id = 0

    def _recv_exact(self, n: int) -> bytes:
        out = b""
        while len(out) < n:
            chunk = self.sock.recv(n - len(out))
            if not chunk:
                raise ConnectionError("DevTools closed the connection")
            out += chunk
        return out

    def _recv_message(self) -> dict[str, Any]:
        data = b""
        while True:
            b0, b1 = self._recv_exact(2)
            n = b1 & 0x7F
            if n == 126:
                n = int.from_bytes(self._recv_exact(2), "big")
            elif n == 127:
                n = int.from_bytes(self._recv_exact(8), "big")
            data += self._recv_exact(n)
            if b0 & 0x80:
                message: dict[str, Any] = json.loads(data)
                return message

    def call(self, method: str, **params: Any) -> dict[str, Any]:
        self._id += 1
        payload = json.dumps({"id": self._id, "method": method, "params": params}).encode()
        mask = os.urandom(4)
        n = len(payload)
        head = bytes([0x81]) + (bytes([0x80 | n]) if n < 126 else bytes([0x80 | 126]) + n.to_bytes(2, "big"))
        self.sock.sendall(head + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(payload)))
        while True:
            msg = self._recv_message()
            if msg.get("id") == self._id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                result: dict[str, Any] = msg["result"]
                return result

    def evaluate(self, expression: str) -> Any:
        return self.call("Runtime.evaluate", expression=expression, returnByValue=True)["result"].get("value")

    def screenshot(self) -> np.ndarray:
        data = base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])
        img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
        assert img is not None
        return img

    def close(self) -> None:
        self.sock.close()


@contextlib.contextmanager
def chromium(url: str, timeout: float = 30.0) -> Iterator[DevTools]:
    """Headless Chromium showing `url`, driven over DevTools; killed at the end."""
    assert CHROMIUM is not None
    profile = tempfile.mkdtemp(prefix="face-chromium-")
    proc = subprocess.Popen(
        [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-extensions", "--disable-dev-shm-usage", "--hide-scrollbars", "--force-device-scale-factor=1",
         f"--window-size={SCREEN[0]},{SCREEN[1] + 80}", f"--user-data-dir={profile}",
         "--remote-debugging-port=0", url],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL,
        start_new_session=True,
    )
    tools = None
    try:
        port_file = Path(profile) / "DevToolsActivePort"
        deadline = time.monotonic() + timeout
        while not (port_file.exists() and port_file.read_text().strip()):
            if time.monotonic() > deadline or proc.poll() is not None:
                raise TimeoutError("chromium did not open its DevTools port")
            time.sleep(0.05)
        port = int(port_file.read_text().split()[0])
        pages: list[dict[str, Any]] = []
        while not pages:
            with contextlib.suppress(OSError):
                targets = json.loads(urlopen(f"http://127.0.0.1:{port}/json/list", timeout=5).read())
                pages = [t for t in targets if t.get("type") == "page"]
            if time.monotonic() > deadline:
                raise TimeoutError("chromium shows no page")
        tools = DevTools(pages[0]["webSocketDebuggerUrl"])
        # The window's own frame takes some of --window-size: fix the page's viewport.
        tools.call("Emulation.setDeviceMetricsOverride", width=SCREEN[0], height=SCREEN[1] + 80,
                   deviceScaleFactor=1, mobile=False)
        yield tools
    finally:
        if tools is not None:
            tools.close()
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        shutil.rmtree(profile, ignore_errors=True)


def expected_rect(cell: tuple[int, int], sc: Scene) -> tuple[int, int, int, int]:
    """Where the face process draws a cell on the screen (layout HF, as in the test)."""
    composer = Composer()
    state = DisplayState(sc, mode="HF")
    ox, oy = composer.heat_origin(state)
    x0, y0, x1, y1 = composer.heat_map(state, SCREEN[0] - ox).cell_rect(cell)
    return (x0 + ox, y0 + oy, x1 + ox, y1 + oy)


def wait_for_peak(tools: DevTools, cell: tuple[int, int], timeout: float) -> np.ndarray:
    """Screenshots until the hottest region lies in `cell` (or the deadline passes)."""
    rect = expected_rect(cell, scene())
    deadline = time.monotonic() + timeout
    while True:
        shot = tools.screenshot()[: SCREEN[1], : SCREEN[0]]
        if shot.shape[:2] == (SCREEN[1], SCREEN[0]) and inside(hottest_box(shot), rect):
            return shot
        if time.monotonic() > deadline:
            cv2.imwrite(str(Path(tempfile.gettempdir()) / "face-web-last.png"), shot)
            raise AssertionError(f"the page never showed the peak in cell {cell} at {rect}; "
                                 f"the hottest region is at {hottest_box(shot)}")


@pytest.mark.skipif(CHROMIUM is None, reason="needs Debian's chromium (apt-get install chromium)")
@pytest.mark.timeout(120)
def test_a_browser_shows_the_live_belief_and_survives_a_restart(system: System) -> None:
    port = free_port()
    system.deploy["processes"]["face"] = {"driver": "web", "port": port}
    system.deploy["processes"]["face"]["planner_sources"] = ["test"]  # the test plays the planner
    system.start("face")
    system.open()
    system.wait_alive("face")
    url = (system.run_dir / "face.url").read_text().strip()
    assert url == f"http://127.0.0.1:{port}/"
    system.publish(belief_msg(peaked((9, 15), (2, 11), 0.7), trial=1, step=3))
    with chromium(url) as tools:
        wait_for_peak(tools, (2, 11), timeout=30)
        tools.evaluate("window.placemateMarker = 'same page'")
        assert tools.evaluate("document.getElementById('step').textContent") == "3"

        system.kill("face")  # a crash: SIGKILL, no goodbye
        system.wait_alive("face", alive=False)
        system.start("face")
        system.wait_alive("face")
        system.publish(belief_msg(peaked((9, 15), (7, 2), 0.7), trial=1, step=4))
        wait_for_peak(tools, (7, 2), timeout=30)
        assert tools.evaluate("window.placemateMarker") == "same page"  # no reload
        assert tools.evaluate("document.getElementById('step').textContent") == "4"
