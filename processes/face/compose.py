"""The whole screen: heat map and face laid out on Baxter's 1024 x 600 display.

Layouts by mode: `HF` the face on the left and the heat map on the right, `H` the heat
map across the screen, `none` the neutral face alone. A caption strip along the bottom
names the trial, the step, the last action, what the robot says and asks, and why a trial
ended when not at the goal ("nearest reachable", "max steps"). The tracking camera's view,
when given, sits in the body's bottom-right corner over whatever is there.
"""

from __future__ import annotations

import cv2
import numpy as np

from placemate.faces.library import Face, FaceLibrary, FacePlayer
from placemate.processes.face.heatmap import HeatMap, TableView, table_view
from placemate.processes.face.state import DisplayState
from placemate.runtime.messages import Scene

SCREEN = (1024, 600)
CAPTION_H = 32
FACE_PANEL_W = 384
CAPTION_BG = (24, 22, 20)
CAPTION_INK = (230, 230, 230)
CAMERA_W = 256  # the camera view's width on the screen (its height keeps the image's aspect)
CAMERA_MARGIN = 8
CAMERA_FRAME = (200, 200, 200)


def view_of(scene: Scene, grid: tuple[int, int] | None = None) -> TableView:
    return table_view(scene.size, grid or scene.grid, [(o.name, o.xy) for o in scene.objects],
                      scene.held)


def caption(state: DisplayState) -> str:
    parts = []
    if state.trial is not None:
        parts.append(f"trial {state.trial}")
    if state.step is not None:
        parts.append(f"step {state.step}")
    if state.action:
        parts.append(state.action)
    words = " ".join(w for w in (state.say, state.question) if w)
    if words:
        parts.append(f'"{words}"')
    if state.reason and state.reason != "goal":
        parts.append(f"({state.reason.replace('_', ' ')})")
    return "   ".join(parts) if parts else "waiting for a trial"


class Composer:
    """Draws screens; keeps the heat map's layout until the table or grid changes."""

    def __init__(self, size: tuple[int, int] = SCREEN, transition_s: float = 0.3) -> None:
        if size[0] < 2 * FACE_PANEL_W or size[1] < 4 * CAPTION_H:
            raise ValueError(f"size: the screen needs at least {2 * FACE_PANEL_W} x {4 * CAPTION_H} px")
        self.size = size
        body_h = size[1] - CAPTION_H
        self._panel_h = body_h
        self.face_panel = FacePlayer(FaceLibrary((FACE_PANEL_W, body_h)), transition_s)
        self.face_full = FaceLibrary((size[0], body_h))
        self._maps: dict[tuple[TableView, int], HeatMap] = {}

    def warm(self) -> None:
        """Draw the face library now, so no frame waits for a face's first drawing."""
        self.face_panel.library.warm()
        self.face_full.frame(Face("neutral"))

    def heat_map(self, state: DisplayState, width: int) -> HeatMap:
        grid = state.probs.shape if state.probs is not None else state.scene.grid
        view = view_of(state.scene, (int(grid[0]), int(grid[1])))
        key = (view, width)
        m = self._maps.get(key)
        if m is None:
            self._maps.clear()
            m = HeatMap(view, (width, self._panel_h))
            self._maps[key] = m
        return m

    def heat_origin(self, state: DisplayState) -> tuple[int, int]:
        """Where the heat-map panel's top-left pixel sits on the screen."""
        return (FACE_PANEL_W, 0) if state.mode == "HF" else (0, 0)

    def camera_box(self, image_size: tuple[int, int]) -> tuple[int, int, int, int]:
        """Where a camera image of (width, height) goes: x, y, width, height on the screen."""
        w, h = image_size
        scale = min(CAMERA_W / w, (self._panel_h // 2) / h)
        bw, bh = max(1, round(w * scale)), max(1, round(h * scale))
        return self.size[0] - CAMERA_MARGIN - bw, self._panel_h - CAMERA_MARGIN - bh, bw, bh

    def render(self, state: DisplayState, now: float, camera: np.ndarray | None = None) -> tuple[np.ndarray, bool]:
        """A new screen for the state (and the camera's view, BGR, if given), and whether
        the face is still animating."""
        w, h = self.size
        screen = np.empty((h, w, 3), dtype=np.uint8)
        body = screen[: self._panel_h]
        animating = False
        if state.mode == "none":
            body[:] = self.face_full.frame(Face("neutral"))
        else:
            x0 = FACE_PANEL_W if state.mode == "HF" else 0
            if state.mode == "HF":
                choice = state.face()
                self.face_panel.show(Face(choice.emotion, choice.degree), now)
                face, animating = self.face_panel.frame(now)
                body[:, :x0] = face
            m = self.heat_map(state, w - x0)
            probs = state.probs
            if probs is None:
                gx, gy = m.view.grid
                probs = np.full((gx, gy), 1.0 / (gx * gy), dtype=np.float32)
            m.render(probs, state.held_xy, state.placed_xy, out=body[:, x0:])
        if camera is not None:
            x, y, bw, bh = self.camera_box((camera.shape[1], camera.shape[0]))
            body[y:y + bh, x:x + bw] = cv2.resize(camera, (bw, bh), interpolation=cv2.INTER_AREA)
            cv2.rectangle(body, (x - 1, y - 1), (x + bw, y + bh), CAMERA_FRAME, 1)
        strip = screen[self._panel_h :]
        strip[:] = CAPTION_BG
        cv2.putText(strip, caption(state), (12, CAPTION_H - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.6,
                    CAPTION_INK, 1, cv2.LINE_AA)
        return screen, animating
