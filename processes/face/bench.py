"""`placemate bench face`: belief message in, screen ready to serve out.

Each sample decodes a belief message from its wire bytes, updates the display state,
draws the screen (layout HF: face and heat map) and encodes the JPEG the web page is
sent: everything between a belief arriving and a screen being ready to serve. The
beliefs move (a drifting peak whose spread changes), so the face changes degree too.

Measured in the same run:
- the baseline: the same screen drawn the straightforward way, every cell its own
  rectangle and the face drawn afresh for every screen (no library, no cached layout);
- delivery: screens pushed through the web driver at 60 Hz to one MJPEG client on
  loopback, counting what arrives and how late (show() to the client holding the part).
"""

from __future__ import annotations

import http.client
import threading
import time
from typing import Any

import numpy as np

TARGETS = {"9x15": 60.0, "18x30": 30.0}
SAMPLES = 300
WARMUP = 20
DELIVERY_HZ = 60.0
DELIVERY_FRAMES = 180


def _scene(grid: tuple[int, int]) -> Any:
    from placemate.runtime.messages import Scene, SceneObject

    return Scene(size=(1.135, 1.88), grid=grid, held="box", objects=(
        SceneObject("bowl", (0.30, 0.45)), SceneObject("fork", (0.55, 0.95)),
        SceneObject("spoon", (0.80, 1.45)), SceneObject("cup", (0.25, 1.60))))


def _beliefs(grid: tuple[int, int], count: int) -> list[bytes]:
    from placemate.runtime.belief import confusion_degree, entropy
    from placemate.runtime.messages import Belief, Header, encode

    gx, gy = grid
    ix, iy = np.mgrid[0:gx, 0:gy]
    out = []
    for k in range(count):
        cx = (gx - 1) * (0.5 + 0.4 * np.sin(k / 17.0))
        cy = (gy - 1) * (0.5 + 0.4 * np.cos(k / 23.0))
        spread = 0.3 + 4.0 * (1.0 + np.sin(k / 11.0))
        p = np.exp(-((ix - cx) ** 2 + (iy - cy) ** 2) / (2.0 * spread**2)) + 1e-6
        p = (p / p.sum()).astype("<f4")
        flat = int(np.argmax(p))
        msg = Belief(trial=1, step=k, shape=grid, probs=p.tobytes(), argmax=(flat // gy, flat % gy),
                     p_max=float(p.max()), entropy=entropy(p), confusion=confusion_degree(p),
                     committed=False)
        out.append(encode(msg, Header(stamp=time.time(), src="bench", seq=k)))
    return out


def _naive_screen(state: Any, grid: tuple[int, int]) -> np.ndarray:
    """The baseline: every cell a rectangle, the face drawn anew, the layout recomputed."""
    import cv2

    from placemate.faces.draw import draw_face
    from placemate.faces.library import Face, params_of
    from placemate.processes.face.belief import heat
    from placemate.processes.face.compose import CAPTION_H, FACE_PANEL_W, SCREEN, caption
    from placemate.processes.face.heatmap import LUT, OBJECT

    w, h = SCREEN
    screen = np.zeros((h, w, 3), dtype=np.uint8)
    choice = state.face()
    screen[: h - CAPTION_H, :FACE_PANEL_W] = draw_face(params_of(Face(choice.emotion, choice.degree)),
                                                       (FACE_PANEL_W, h - CAPTION_H))
    gx, gy = grid
    cell = min((w - FACE_PANEL_W - 12) // gy, (h - CAPTION_H - 44) // gx)
    hot = heat(state.probs)
    for i in range(gx):
        for j in range(gy):
            x, y = FACE_PANEL_W + 6 + j * cell, 22 + i * cell
            colour = tuple(int(c) for c in LUT[int(hot[i, j] * 255.0 + 0.5)])
            cv2.rectangle(screen, (x, y), (x + cell - 1, y + cell - 1), colour, -1)
            cv2.rectangle(screen, (x, y), (x + cell - 1, y + cell - 1), (70, 70, 70), 1)
    for o in state.scene.objects:
        c = (FACE_PANEL_W + 6 + int(o.xy[1] / 1.88 * gy * cell), 22 + int(o.xy[0] / 1.135 * gx * cell))
        cv2.circle(screen, c, 8, OBJECT, -1, cv2.LINE_AA)
        cv2.putText(screen, o.name, (c[0] + 10, c[1] + 5), cv2.FONT_HERSHEY_SIMPLEX, 0.5, OBJECT, 1)
    cv2.putText(screen, caption(state), (12, h - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.6, OBJECT, 1)
    return screen


def measure(grid: tuple[int, int], samples: int = SAMPLES, naive: bool = False) -> dict[str, float]:
    import cv2

    from placemate.processes.face.compose import Composer
    from placemate.processes.face.state import DisplayState
    from placemate.runtime.messages import Belief, decode

    composer = Composer()
    composer.warm()
    state = DisplayState(_scene(grid), mode="HF", held_xy=(0.1, 0.9))
    times = []
    for i, data in enumerate(_beliefs(grid, samples + WARMUP)):
        t0 = time.perf_counter()
        _, msg = decode(Belief, data)
        state.on_belief(msg)
        frame = _naive_screen(state, grid) if naive else composer.render(state, time.monotonic())[0]
        ok, _ = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, 85])
        dt = time.perf_counter() - t0
        if not ok:
            raise RuntimeError("JPEG encoding failed")
        if i >= WARMUP:  # the first screens warm caches and allocators
            times.append(dt)
    arr = np.array(times)
    return {"fps": float(1.0 / arr.mean()), "p50_ms": float(np.percentile(arr, 50) * 1e3),
            "p99_ms": float(np.percentile(arr, 99) * 1e3)}


def measure_delivery(grid: tuple[int, int] = (9, 15)) -> dict[str, float]:
    """Screens pushed at DELIVERY_HZ through the web driver to one MJPEG client."""
    import logging
    import tempfile
    from pathlib import Path
    from urllib.parse import urlparse

    from placemate.drivers.face import WebDisplayConfig, make_display
    from placemate.processes.face.compose import Composer
    from placemate.processes.face.state import DisplayState
    from placemate.runtime.messages import Belief, decode

    composer = Composer()
    composer.warm()
    state = DisplayState(_scene(grid), mode="HF")
    screens = []
    for data in _beliefs(grid, DELIVERY_FRAMES):
        state.on_belief(decode(Belief, data)[1])
        screens.append(composer.render(state, time.monotonic())[0])
    with tempfile.TemporaryDirectory() as tmp:
        display: Any = make_display(WebDisplayConfig(port=0), run_dir=Path(tmp), name="bench",
                                    log=logging.getLogger("placemate.bench"))
        shown: dict[int, float] = {}
        arrived: dict[int, float] = {}
        u = urlparse(display.url)
        conn = http.client.HTTPConnection(u.hostname, u.port, timeout=5)
        display.show(screens[0], {})
        conn.request("GET", "/stream.mjpg")
        resp = conn.getresponse()
        done = threading.Event()

        def read() -> None:
            while not done.is_set():
                headers: dict[str, str] = {}
                while True:
                    line = resp.readline().strip()
                    if not line and headers:
                        break
                    if b":" in line:
                        k, v = line.decode().split(":", 1)
                        headers[k.strip().lower()] = v.strip()
                resp.read(int(headers["content-length"]))
                arrived.setdefault(int(headers["x-frame"]), time.perf_counter())

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        base = display.hub.seq
        start = time.perf_counter()
        for k, screen in enumerate(screens):
            due = start + k / DELIVERY_HZ
            time.sleep(max(0.0, due - time.perf_counter()))
            shown[base + k + 1] = time.perf_counter()
            display.show(screen, {"step": k})
        last = base + len(screens)
        deadline = time.perf_counter() + 2.0
        while last not in arrived and time.perf_counter() < deadline:
            time.sleep(0.01)
        elapsed = max(arrived.get(last, time.perf_counter()) - start, 1e-9)
        done.set()
        conn.close()
        display.close()
    late = np.array([arrived[s] - shown[s] for s in shown if s in arrived]) * 1e3
    got = sum(1 for s in shown if s in arrived)
    return {"pushed": float(len(shown)), "delivered": float(got), "fps": got / elapsed,
            "p50_ms": float(np.percentile(late, 50)) if got else float("nan"),
            "p99_ms": float(np.percentile(late, 99)) if got else float("nan")}


def bench() -> dict[str, Any]:
    print(f"face: belief message -> screen drawn and JPEG-encoded, {SAMPLES} samples per grid")
    figures: dict[str, dict[str, float]] = {}
    for name, grid in (("9x15", (9, 15)), ("18x30", (18, 30))):
        base = measure(grid, naive=True)
        r = measure(grid)
        figures[name] = r
        print(f"  {name:>6}: {r['fps']:7.1f} fps  p50 {r['p50_ms']:.2f} ms  p99 {r['p99_ms']:.2f} ms   "
              f"baseline (per-cell rectangles, face drawn per screen) {base['fps']:6.1f} fps  "
              f"-> {r['fps'] / base['fps']:.1f}x; target {TARGETS[name]:.0f} fps "
              f"({'met' if r['fps'] >= TARGETS[name] else 'MISSED'})")
        figures[f"baseline_{name}"] = base
    d = measure_delivery()
    print(f"  MJPEG to one browser-like client at {DELIVERY_HZ:.0f} Hz: delivered {d['delivered']:.0f} of "
          f"{d['pushed']:.0f} screens at {d['fps']:.1f} fps, latency p50 {d['p50_ms']:.2f} ms "
          f"p99 {d['p99_ms']:.2f} ms")
    return {"face": {
        "fps_9x15": round(figures["9x15"]["fps"], 1),
        "fps_18x30": round(figures["18x30"]["fps"], 1),
        "p99_ms": round(max(figures["9x15"]["p99_ms"], figures["18x30"]["p99_ms"]), 3),
        "baseline_fps_9x15": round(figures["baseline_9x15"]["fps"], 1),
        "baseline_fps_18x30": round(figures["baseline_18x30"]["fps"], 1),
        "mjpeg_fps": round(d["fps"], 1),
        "mjpeg_delivered": int(d["delivered"]),
        "mjpeg_pushed": int(d["pushed"]),
        "mjpeg_p99_ms": round(d["p99_ms"], 3),
    }}
