"""Drawing one face from a handful of parameters, with OpenCV.

A face is described by `FaceParams` in a design space of 1024 x 600 pixels (Baxter's
screen) with the origin at the face's centre and y pointing down. Every feature lies
within 300 design pixels of the centre, so a frame of any size shows the whole face,
scaled by min(width, height) / 600 and centred. Coordinates are drawn with sub-pixel
precision (OpenCV's `shift`), so a small change of a parameter changes the picture a
little, never by a jump: that is what makes the 120 confusion degrees distinct and smooth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import cv2
import numpy as np

DESIGN_SIZE = (1024, 600)
FEATURE_RADIUS = 300.0
SHIFT = 4
ONE = 1 << SHIFT

BACKGROUND = (58, 40, 30)
SCLERA = (244, 244, 240)
IRIS = (150, 118, 38)
PUPIL = (28, 22, 20)
INK = (232, 224, 214)
MOUTH_INSIDE = (52, 36, 92)
BLUSH = (140, 120, 238)

EYE_X = 150.0
EYE_Y = -40.0
EYE_RX = 72.0
EYE_RY = 66.0
IRIS_R = 32.0
PUPIL_R = 15.0
BROW_Y = -150.0
BROW_HALF = 62.0
MOUTH_Y = 150.0


@dataclass(frozen=True)
class FaceParams:
    """What a face looks like; every field changes one feature continuously."""

    tilt: float = 0.0  # degrees the whole face leans, clockwise on screen
    eye_open_l: float = 0.85  # openness of the eye on the viewer's left, 0..1
    eye_open_r: float = 0.85
    gaze_x: float = 0.0  # where the irises look, -1 (viewer's left) .. 1
    gaze_y: float = 0.0  # -1 up .. 1 down
    brow_raise_l: float = 0.0  # design px up
    brow_raise_r: float = 0.0
    brow_angle_l: float = 0.0  # degrees; positive lowers the brow's inner end (a frown)
    brow_angle_r: float = 0.0
    mouth_curve: float = 6.0  # design px; positive is a smile
    mouth_wave: float = 0.0  # amplitude of a squiggle, design px
    mouth_slant: float = 0.0  # degrees
    mouth_width: float = 70.0  # half width, design px
    mouth_open: float = 0.0  # design px
    blush: float = 0.0  # 0..1

    def lerp(self, other: FaceParams, u: float) -> FaceParams:
        """The face a fraction `u` of the way from this one to `other`."""
        values = {
            f.name: (1.0 - u) * getattr(self, f.name) + u * getattr(other, f.name)
            for f in fields(self)
        }
        return FaceParams(**values)


def _rotate(points: np.ndarray, degrees: float, centre: tuple[float, float]) -> np.ndarray:
    a = math.radians(degrees)
    c, s = math.cos(a), math.sin(a)
    cx, cy = centre
    x = points[:, 0] - cx
    y = points[:, 1] - cy
    return np.stack([cx + c * x - s * y, cy + s * x + c * y], axis=1)


def _ellipse(cx: float, cy: float, rx: float, ry: float, n: int = 72) -> np.ndarray:
    t = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    return np.stack([cx + rx * np.cos(t), cy + ry * np.sin(t)], axis=1)


class _Canvas:
    """Maps design coordinates (tilted) onto the pixels of one frame."""

    def __init__(self, size: tuple[int, int], tilt: float) -> None:
        w, h = size
        self.scale = min(w, h) / DESIGN_SIZE[1]
        self.centre = (w / 2.0, h / 2.0)
        self.tilt = tilt
        self.img = np.empty((h, w, 3), dtype=np.uint8)
        self.img[:] = BACKGROUND

    def px(self, points: np.ndarray) -> np.ndarray:
        p = _rotate(points, self.tilt, (0.0, 0.0)) * self.scale
        p[:, 0] += self.centre[0]
        p[:, 1] += self.centre[1]
        return np.round(p * ONE).astype(np.int32)

    def length(self, v: float) -> int:
        return max(1, round(v * self.scale))

    def fill(self, points: np.ndarray, colour: tuple[int, int, int], img: np.ndarray | None = None) -> None:
        target = self.img if img is None else img
        cv2.fillPoly(target, [self.px(points)], colour, cv2.LINE_AA, SHIFT)

    def line(self, points: np.ndarray, colour: tuple[int, int, int], thickness: float) -> None:
        cv2.polylines(self.img, [self.px(points)], False, colour, self.length(thickness), cv2.LINE_AA, SHIFT)


def _eye(canvas: _Canvas, cx: float, openness: float, p: FaceParams) -> None:
    """Sclera, iris, pupil and highlight, clipped to the opening of the lids."""
    ry = max(2.0, EYE_RY * openness)
    outline = _ellipse(cx, EYE_Y, EYE_RX, ry)
    ix = cx + p.gaze_x * (EYE_RX - IRIS_R - 6.0)
    iy = EYE_Y + p.gaze_y * (EYE_RY - IRIS_R - 4.0)
    # Only the eye's bounding box is blended (a whole-frame blend is ten times slower).
    box = canvas.px(outline) >> SHIFT
    h, w = canvas.img.shape[:2]
    x0, y0 = max(0, int(box[:, 0].min()) - 2), max(0, int(box[:, 1].min()) - 2)
    x1, y1 = min(w, int(box[:, 0].max()) + 3), min(h, int(box[:, 1].max()) + 3)
    roi = canvas.img[y0:y1, x0:x1]
    origin = np.array([x0 * ONE, y0 * ONE], dtype=np.int32)

    def fill(target: np.ndarray, points: np.ndarray, colour: tuple[int, int, int]) -> None:
        cv2.fillPoly(target, [canvas.px(points) - origin], colour, cv2.LINE_AA, SHIFT)

    mask = np.zeros(roi.shape[:2], dtype=np.uint8)
    fill(mask, outline, (255, 255, 255))
    layer = roi.copy()
    fill(layer, outline, SCLERA)
    fill(layer, _ellipse(ix, iy, IRIS_R, IRIS_R), IRIS)
    fill(layer, _ellipse(ix, iy, PUPIL_R, PUPIL_R), PUPIL)
    fill(layer, _ellipse(ix + 11.0, iy - 12.0, 7.0, 7.0), SCLERA)
    alpha = mask.astype(np.float32)[:, :, None] / 255.0
    roi[:] = (layer * alpha + roi * (1.0 - alpha)).astype(np.uint8)
    canvas.line(np.vstack([outline, outline[:1]]), INK, 4.0)


def _brow(canvas: _Canvas, cx: float, raise_px: float, angle: float, inner_sign: float) -> None:
    x = np.linspace(-BROW_HALF, BROW_HALF, 17)
    arch = -10.0 * (1.0 - (x / BROW_HALF) ** 2)
    points = np.stack([cx + x, BROW_Y - raise_px + arch], axis=1)
    # Rotating clockwise by +angle lowers the end at +x; the inner end is at +x for the
    # viewer's left brow and at -x for the right one.
    points = _rotate(points, angle * inner_sign, (cx, BROW_Y - raise_px))
    canvas.line(points, INK, 13.0)


def _mouth(canvas: _Canvas, p: FaceParams) -> None:
    w = max(10.0, p.mouth_width)
    x = np.linspace(-w, w, 41)
    shape = 1.0 - (x / w) ** 2
    upper = MOUTH_Y + p.mouth_curve * shape + p.mouth_wave * np.sin(2.5 * math.pi * x / w)
    upper_pts = _rotate(np.stack([x, upper], axis=1), p.mouth_slant, (0.0, MOUTH_Y))
    if p.mouth_open > 0.5:
        lower = upper + p.mouth_open * shape
        lower_pts = _rotate(np.stack([x, lower], axis=1), p.mouth_slant, (0.0, MOUTH_Y))
        canvas.fill(np.vstack([upper_pts, lower_pts[::-1]]), MOUTH_INSIDE)
        canvas.line(lower_pts, INK, 8.0)
    canvas.line(upper_pts, INK, 10.0)


def _blush(canvas: _Canvas, amount: float) -> None:
    if amount <= 0.01:
        return
    layer = canvas.img.copy()
    for cx in (-EYE_X - 30.0, EYE_X + 30.0):
        canvas.fill(_ellipse(cx, 70.0, 48.0, 22.0), BLUSH, layer)
    cv2.addWeighted(layer, 0.55 * min(1.0, amount), canvas.img, 1.0 - 0.55 * min(1.0, amount), 0.0,
                    dst=canvas.img)


def draw_face(params: FaceParams, size: tuple[int, int] = DESIGN_SIZE) -> np.ndarray:
    """A BGR frame of `size` (width, height) showing the face."""
    if size[0] < 8 or size[1] < 8:
        raise ValueError(f"size: a face needs at least 8 x 8 pixels, got {size[0]} x {size[1]}")
    canvas = _Canvas(size, params.tilt)
    _blush(canvas, params.blush)
    _eye(canvas, -EYE_X, params.eye_open_l, params)
    _eye(canvas, EYE_X, params.eye_open_r, params)
    _brow(canvas, -EYE_X, params.brow_raise_l, params.brow_angle_l, 1.0)
    _brow(canvas, EYE_X, params.brow_raise_r, params.brow_angle_r, -1.0)
    _mouth(canvas, params)
    return canvas.img
