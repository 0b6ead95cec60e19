"""The web display: a page with the live screen (MJPEG) and the status (server-sent events).

Standard library only (`http.server`, one thread per client). Routes:
  `/`              the page
  `/stream.mjpg`   multipart/x-mixed-replace JPEG screens, one part per new screen, each
                   with an `X-Frame` header (its number); the last one goes again every
                   `KEEPALIVE_S`, so dead clients are noticed
  `/frame.jpg`     the latest screen
  `/events`        text/event-stream of the status (trial, step, action, question, ...)
  `/status.json`   the latest status
Every status carries `boot`, an id of this server's life: when the face process restarts
the page's EventSource reconnects by itself, sees a new `boot` and reopens the stream.
JPEG encoding happens once per screen, on the first client thread that needs it.
"""

from __future__ import annotations

import contextlib
import json
import logging
import threading
import uuid
from collections.abc import Mapping
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from placemate.drivers.face import WebDisplayConfig

BOUNDARY = "placemate-frame"
KEEPALIVE_S = 2.0


class FrameHub:
    """The latest screen and status, shared between the process loop and client threads."""

    def __init__(self, jpeg_quality: int) -> None:
        self.boot = uuid.uuid4().hex[:12]
        self._cond = threading.Condition()
        self._frame: np.ndarray | None = None
        self._jpeg: bytes | None = None
        self._jpeg_lock = threading.Lock()
        self.seq = 0
        self.status: dict[str, Any] = {"boot": self.boot, "frame": 0}
        self.status_seq = 0
        self.closed = False
        self._quality = jpeg_quality

    def put(self, frame: np.ndarray, status: Mapping[str, Any]) -> None:
        with self._cond:
            self._frame = frame
            self._jpeg = None
            self.seq += 1
            self.status = {**status, "boot": self.boot, "frame": self.seq}
            self.status_seq += 1
            self._cond.notify_all()

    def jpeg(self) -> tuple[int, bytes | None]:
        """The latest screen's sequence number and JPEG bytes (encoded once)."""
        with self._jpeg_lock:
            with self._cond:
                seq, frame, jpeg = self.seq, self._frame, self._jpeg
            if frame is None:
                return seq, None
            if jpeg is None:
                ok, buf = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, self._quality])
                if not ok:
                    raise RuntimeError("OpenCV failed to encode a JPEG")
                jpeg = buf.tobytes()
                with self._cond:
                    if self.seq == seq:
                        self._jpeg = jpeg
            return seq, jpeg

    def wait(self, attr: str, last: int, timeout: float) -> int:
        """Block until `attr` ("seq" or "status_seq") passes `last`, the hub closes or the
        timeout passes; returns its value."""
        with self._cond:
            self._cond.wait_for(lambda: getattr(self, attr) != last or self.closed, timeout)
            value: int = getattr(self, attr)
            return value

    def close(self) -> None:
        with self._cond:
            self.closed = True
            self._cond.notify_all()


def _page() -> bytes:
    return resources.files("placemate.drivers.face").joinpath("page.html").read_bytes()


class _Handler(BaseHTTPRequestHandler):
    server: _Server
    protocol_version = "HTTP/1.1"

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 (the base's name)
        self.server.log.debug("%s %s", self.address_string(), format % args)

    def do_GET(self) -> None:  # noqa: N802 (http.server's name)
        path = self.path.split("?", 1)[0]
        routes = {
            "/": self._index,
            "/index.html": self._index,
            "/stream.mjpg": self._stream,
            "/frame.jpg": self._frame,
            "/events": self._events,
            "/status.json": self._status,
        }
        route = routes.get(path)
        if route is None:
            self.send_error(HTTPStatus.NOT_FOUND, "no such page; try /")
            return
        with contextlib.suppress(BrokenPipeError, ConnectionResetError, TimeoutError):
            route()  # a client that goes away ends its route

    def _send(self, body: bytes, content_type: str) -> None:
        self.send_response(HTTPStatus.OK)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(body)

    def _index(self) -> None:
        self._send(self.server.page, "text/html; charset=utf-8")

    def _status(self) -> None:
        self._send(json.dumps(self.server.hub.status).encode(), "application/json")

    def _frame(self) -> None:
        _, jpeg = self.server.hub.jpeg()
        if jpeg is None:
            self.send_error(HTTPStatus.SERVICE_UNAVAILABLE, "no screen yet")
            return
        self._send(jpeg, "image/jpeg")

    def _stream(self) -> None:
        hub = self.server.hub
        self.close_connection = True
        self.send_response(HTTPStatus.OK)
        self.send_header("Content-Type", f"multipart/x-mixed-replace; boundary={BOUNDARY}")
        self.send_header("Cache-Control", "no-store")
        self.send_header("Connection", "close")
        self.end_headers()
        self.wfile.write(f"--{BOUNDARY}\r\n".encode())
        last = -1
        while not hub.closed:
            seq, jpeg = hub.jpeg()
            if jpeg is not None and seq != last:
                # The boundary goes out right after the part, so the browser shows the
                # part at once instead of when the next one starts.
                head = (f"Content-Type: image/jpeg\r\nContent-Length: {len(jpeg)}\r\n"
                        f"X-Frame: {seq}\r\n\r\n").encode()
                self.wfile.write(head + jpeg + f"\r\n--{BOUNDARY}\r\n".encode())
                self.wfile.flush()
                last = seq
            if hub.wait("seq", last, KEEPALIVE_S) == last:
                last = -1  # nothing new: send the same screen again as a keep-alive

    def _events(self) -> None:
        hub = self.server.hub
        self.close_connection = True
        self.send_response(HTTPStatus.OK)
        self.send_header("Content-Type", "text/event-stream")
        self.send_header("Cache-Control", "no-store")
        self.send_header("Connection", "close")
        self.end_headers()
        self.wfile.write(b"retry: 500\n\n")
        last = -1
        while not hub.closed:
            if hub.status_seq != last:
                last = hub.status_seq
                self.wfile.write(f"data: {json.dumps(hub.status)}\n\n".encode())
            else:
                self.wfile.write(b": keep-alive\n\n")
            self.wfile.flush()
            hub.wait("status_seq", last, KEEPALIVE_S)


class _Server(ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = True

    def __init__(self, address: tuple[str, int], hub: FrameHub, log: logging.Logger) -> None:
        self.hub = hub
        self.log = log
        self.page = _page()
        super().__init__(address, _Handler)


class WebDisplay:
    every_frame = False

    def __init__(self, config: WebDisplayConfig, *, address_file: Path, log: logging.Logger) -> None:
        self.hub = FrameHub(config.jpeg_quality)
        self.log = log
        try:
            self._server = _Server((config.bind, config.port), self.hub, log)
        except OSError as e:
            raise OSError(f"port: cannot listen on {config.bind}:{config.port} ({e.strerror}); "
                          "choose another port, or 0 for a free one") from None
        host, port = str(self._server.server_address[0]), int(self._server.server_address[1])
        shown = f"[{host}]" if ":" in host else host
        self.url = f"http://{shown}:{port}/"
        self.address_file = address_file
        address_file.parent.mkdir(parents=True, exist_ok=True)
        address_file.write_text(self.url + "\n")
        self._thread = threading.Thread(target=self._server.serve_forever, kwargs={"poll_interval": 0.2},
                                        name="face-web", daemon=True)
        self._thread.start()
        log.info("display page at %s (address in %s)", self.url, address_file)

    def show(self, frame: np.ndarray, status: Mapping[str, Any]) -> None:
        self.hub.put(frame, status)

    def close(self) -> None:
        self.hub.close()
        self._server.shutdown()
        self._server.server_close()
        self._thread.join(timeout=2.0)
        self.address_file.unlink(missing_ok=True)
