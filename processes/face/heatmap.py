"""The heat map of a belief: a top view of the table as the person sees it.

The person stands across the table from the robot, so the view has the robot's edge
(x = 0) at the top and the person's edge (x = Tx) at the bottom; the person's left
(-y) is on the left. Cell [ix, iy] is thus row ix, column iy of the grid, and the
belief array (Gx, Gy) maps onto the picture without a transpose.

Heat (see `processes.face.belief.heat`) runs from green (cold) through yellow to red.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from placemate.processes.face.belief import heat

GRID_LINE = (70, 70, 70)
BORDER = (40, 40, 40)
OUTLINE = (255, 255, 255)
OUTLINE_EDGE = (20, 20, 20)
OBJECT = (235, 235, 235)
OBJECT_EDGE = (30, 30, 30)
HELD = (200, 90, 30)
PANEL = (34, 30, 28)
LABEL = (220, 220, 220)
FONT = cv2.FONT_HERSHEY_SIMPLEX


def _colour_lut() -> np.ndarray:
    """256 BGR colours from green (cold) through yellow to red (hot)."""
    hue = np.linspace(60, 0, 256).astype(np.uint8)  # OpenCV hue is degrees / 2
    hsv = np.stack([hue, np.full(256, 210, np.uint8), np.full(256, 225, np.uint8)], axis=1)
    lut: np.ndarray = cv2.cvtColor(hsv[None, :, :], cv2.COLOR_HSV2BGR)[0]
    return lut


LUT = _colour_lut()


@dataclass(frozen=True)
class TableView:
    """What the heat map draws besides the belief: the table and its objects."""

    size: tuple[float, float]  # (Tx, Ty) metres
    grid: tuple[int, int]  # (Gx, Gy)
    objects: tuple[tuple[str, tuple[float, float]], ...]
    held: str


class HeatMap:
    """Renders beliefs for one table view into a panel of `panel` (width, height) pixels.

    The table keeps its aspect; cells are whole pixels wide where they fit, so each
    cell's rectangle is exact (`cell_rect`).
    """

    def __init__(self, view: TableView, panel: tuple[int, int]) -> None:
        self.view = view
        self.panel = panel
        tx, ty = view.size
        gx, gy = view.grid
        margin_top, margin_bottom, margin_side = 22, 22, 6
        avail_w = panel[0] - 2 * margin_side
        avail_h = panel[1] - margin_top - margin_bottom
        if avail_w < gy or avail_h < gx:
            raise ValueError(f"panel: {panel[0]} x {panel[1]} px is too small for a {gx} x {gy} grid")
        px_per_m = min(avail_w / ty, avail_h / tx)
        self.cell_w = max(1, int(px_per_m * ty / gy))
        self.cell_h = max(1, int(px_per_m * tx / gx))
        self.map_w = self.cell_w * gy
        self.map_h = self.cell_h * gx
        self.x0 = (panel[0] - self.map_w) // 2
        self.y0 = margin_top + (avail_h - self.map_h) // 2
        self._base = self._draw_base()

    def cell_rect(self, cell: tuple[int, int]) -> tuple[int, int, int, int]:
        """(x0, y0, x1, y1) pixels of a cell in the panel, end-exclusive."""
        ix, iy = cell
        x = self.x0 + iy * self.cell_w
        y = self.y0 + ix * self.cell_h
        return (x, y, x + self.cell_w, y + self.cell_h)

    def to_px(self, xy: tuple[float, float]) -> tuple[int, int]:
        """Table-frame metres to panel pixels (column from y, row from x)."""
        tx, ty = self.view.size
        return (round(self.x0 + xy[1] / ty * self.map_w), round(self.y0 + xy[0] / tx * self.map_h))

    def _draw_base(self) -> np.ndarray:
        img = np.empty((self.panel[1], self.panel[0], 3), dtype=np.uint8)
        img[:] = PANEL
        cv2.rectangle(img, (self.x0 - 3, self.y0 - 3), (self.x0 + self.map_w + 2, self.y0 + self.map_h + 2),
                      BORDER, -1)
        _centred(img, "robot", (self.x0 + self.map_w // 2, self.y0 - 7), 0.5)
        _centred(img, "you", (self.x0 + self.map_w // 2, self.y0 + self.map_h + 17), 0.5)
        return img

    def render(self, probs: np.ndarray, held_xy: tuple[float, float] | None = None,
               placed_xy: tuple[float, float] | None = None, out: np.ndarray | None = None) -> np.ndarray:
        """The panel for `probs` (shape (Gx, Gy)); drawn into `out` if given."""
        gx, gy = self.view.grid
        if probs.shape != (gx, gy):
            raise ValueError(f"probs: shape {probs.shape} does not match the grid {gx} x {gy}")
        img = out if out is not None else np.empty_like(self._base)
        img[:] = self._base
        colours = LUT[(heat(probs) * 255.0 + 0.5).astype(np.uint8)]
        cells = cv2.resize(colours, (self.map_w, self.map_h), interpolation=cv2.INTER_NEAREST)
        img[self.y0 : self.y0 + self.map_h, self.x0 : self.x0 + self.map_w] = cells
        if self.cell_w >= 6 and self.cell_h >= 6:
            for iy in range(1, gy):
                x = self.x0 + iy * self.cell_w
                cv2.line(img, (x, self.y0), (x, self.y0 + self.map_h - 1), GRID_LINE, 1)
            for ix in range(1, gx):
                y = self.y0 + ix * self.cell_h
                cv2.line(img, (self.x0, y), (self.x0 + self.map_w - 1, y), GRID_LINE, 1)
        flat = int(np.argmax(probs))
        x0, y0, x1, y1 = self.cell_rect((flat // gy, flat % gy))
        cv2.rectangle(img, (x0 - 1, y0 - 1), (x1, y1), OUTLINE_EDGE, 4)
        cv2.rectangle(img, (x0, y0), (x1 - 1, y1 - 1), OUTLINE, 2)
        self._draw_objects(img, held_xy, placed_xy)
        return img

    def _draw_objects(self, img: np.ndarray, held_xy: tuple[float, float] | None,
                      placed_xy: tuple[float, float] | None) -> None:
        r = max(4, min(self.cell_w, self.cell_h) // 3)
        for name, xy in self.view.objects:
            c = self.to_px(xy)
            cv2.circle(img, c, r + 2, OBJECT_EDGE, -1, cv2.LINE_AA)
            cv2.circle(img, c, r, OBJECT, -1, cv2.LINE_AA)
            _label(img, name, (c[0] + r + 4, c[1] + 5))
        for marker, tag in ((held_xy, "held"), (placed_xy, "placed")):
            if marker is None:
                continue
            c = self.to_px(marker)
            cv2.rectangle(img, (c[0] - r - 2, c[1] - r - 2), (c[0] + r + 2, c[1] + r + 2), OBJECT_EDGE, -1)
            cv2.rectangle(img, (c[0] - r, c[1] - r), (c[0] + r, c[1] + r), HELD, -1)
            _label(img, f"{self.view.held} ({tag})", (c[0] + r + 5, c[1] + 5))


def _label(img: np.ndarray, text: str, org: tuple[int, int], scale: float = 0.5) -> None:
    """White text on a dark tag, readable on any heat."""
    (w, h), base = cv2.getTextSize(text, FONT, scale, 1)
    x, y = org
    cv2.rectangle(img, (x - 3, y - h - 4), (x + w + 3, y + base), OBJECT_EDGE, -1)
    cv2.putText(img, text, (x, y), FONT, scale, OBJECT, 1, cv2.LINE_AA)


def _centred(img: np.ndarray, text: str, centre: tuple[int, int], scale: float) -> None:
    (w, _), _ = cv2.getTextSize(text, FONT, scale, 1)
    cv2.putText(img, text, (centre[0] - w // 2, centre[1]), FONT, scale, LABEL, 1, cv2.LINE_AA)


def table_view(size: Sequence[float], grid: Sequence[int],
               objects: Sequence[tuple[str, tuple[float, float]]], held: str) -> TableView:
    return TableView((float(size[0]), float(size[1])), (int(grid[0]), int(grid[1])),
                     tuple((n, (float(xy[0]), float(xy[1]))) for n, xy in objects), held)
