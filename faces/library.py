"""The face library: the robot's emotions by degree, rendered once and kept.

Emotions: `confusion` with degrees 0..119 (0 is the neutral face, 119 the most
confused: the head leans, one brow rises while the other frowns, one eye narrows, the
irises look up and aside, the mouth slants into a squiggle), `neutral` and `pleased`
(degree 0 only). Every parameter moves linearly with the degree, so neighbouring
degrees differ a little and the 120 frames are all distinct. A change of emotion goes
through a short transition: faces interpolated between the two.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import cv2
import numpy as np

from placemate.faces.draw import DESIGN_SIZE, FaceParams, draw_face

CONFUSION_DEGREES = 120
MAX_DEGREE = CONFUSION_DEGREES - 1
EMOTIONS = ("neutral", "pleased", "confusion")
TRANSITION_STEPS = 8

NEUTRAL = FaceParams()
PLEASED = FaceParams(
    eye_open_l=0.5,
    eye_open_r=0.5,
    gaze_y=-0.15,
    brow_raise_l=16.0,
    brow_raise_r=16.0,
    brow_angle_l=-8.0,
    brow_angle_r=-8.0,
    mouth_curve=40.0,
    mouth_width=96.0,
    mouth_open=22.0,
    blush=0.8,
)
MOST_CONFUSED = FaceParams(
    tilt=11.0,
    eye_open_l=0.45,
    eye_open_r=1.0,
    gaze_x=0.6,
    gaze_y=-0.55,
    brow_raise_l=-10.0,
    brow_raise_r=34.0,
    brow_angle_l=18.0,
    brow_angle_r=-12.0,
    mouth_curve=-14.0,
    mouth_wave=11.0,
    mouth_slant=-12.0,
    mouth_width=60.0,
)


@dataclass(frozen=True)
class Face:
    """One entry of the library: an emotion at a degree."""

    emotion: str
    degree: int = 0

    def __post_init__(self) -> None:
        if self.emotion not in EMOTIONS:
            raise ValueError(f"emotion: must be one of {', '.join(EMOTIONS)}; got {self.emotion!r}")
        top = MAX_DEGREE if self.emotion == "confusion" else 0
        if not 0 <= self.degree <= top:
            raise ValueError(f"degree: {self.emotion} takes 0..{top}; got {self.degree}")


def params_of(face: Face) -> FaceParams:
    """The drawing parameters of a library entry."""
    if face.emotion == "neutral":
        return NEUTRAL
    if face.emotion == "pleased":
        return PLEASED
    return NEUTRAL.lerp(MOST_CONFUSED, face.degree / MAX_DEGREE)


class FaceLibrary:
    """Frames of every face at one size, each drawn on first use and then kept.

    `warm()` draws the whole library up front. Frames are shared: never write into one.
    Transition frames are kept for the most recent `keep_transitions` pairs of faces.
    """

    def __init__(self, size: tuple[int, int] = DESIGN_SIZE, keep_transitions: int = 8) -> None:
        self.size = size
        self._frames: dict[Face, np.ndarray] = {}
        self._transitions: OrderedDict[tuple[Face, Face], list[np.ndarray]] = OrderedDict()
        self._keep_transitions = keep_transitions

    def frame(self, face: Face) -> np.ndarray:
        img = self._frames.get(face)
        if img is None:
            img = draw_face(params_of(face), self.size)
            img.flags.writeable = False
            self._frames[face] = img
        return img

    def confusion(self, degree: int) -> np.ndarray:
        return self.frame(Face("confusion", degree))

    def warm(self) -> None:
        """Draw every face of the library now rather than on first use."""
        self.frame(Face("neutral"))
        self.frame(Face("pleased"))
        for d in range(CONFUSION_DEGREES):
            self.confusion(d)

    def transition(self, start: Face, end: Face) -> list[np.ndarray]:
        """The frames from `start` to `end`, excluding `start`, ending with `end`'s own frame."""
        key = (start, end)
        frames = self._transitions.get(key)
        if frames is None:
            a, b = params_of(start), params_of(end)
            frames = [draw_face(a.lerp(b, k / TRANSITION_STEPS), self.size)
                      for k in range(1, TRANSITION_STEPS)]
            frames.append(self.frame(end))
            self._transitions[key] = frames
            while len(self._transitions) > self._keep_transitions:
                self._transitions.popitem(last=False)
        else:
            self._transitions.move_to_end(key)
        return frames


SHEET_DEGREES = (0, 30, 60, 90, 119)


def contact_sheet(degrees: tuple[int, ...] = SHEET_DEGREES, extra: tuple[str, ...] = ("pleased",),
                  tile: tuple[int, int] = (512, 300)) -> np.ndarray:
    """Faces side by side with their names, for a person to judge at a glance."""
    library = FaceLibrary(tile)
    faces = [Face("confusion", d) for d in degrees] + [Face(e) for e in extra]
    label_h = 36
    cols = 3
    rows = (len(faces) + cols - 1) // cols
    sheet = np.full((rows * (tile[1] + label_h), cols * tile[0], 3), 255, dtype=np.uint8)
    for i, face in enumerate(faces):
        r, c = divmod(i, cols)
        x, y = c * tile[0], r * (tile[1] + label_h)
        sheet[y : y + tile[1], x : x + tile[0]] = library.frame(face)
        name = f"confusion {face.degree}" if face.emotion == "confusion" else face.emotion
        cv2.putText(sheet, name, (x + 12, y + tile[1] + 26), cv2.FONT_HERSHEY_SIMPLEX, 0.8,
                    (30, 30, 30), 2, cv2.LINE_AA)
    return sheet


class FacePlayer:
    """Which frame of the face to show at a time: the chosen face, or, for a while after
    the emotion changed, the transition toward it. Changes of degree within an emotion
    show at once (degrees are already small steps)."""

    def __init__(self, library: FaceLibrary, transition_s: float = 0.3) -> None:
        self.library = library
        self.transition_s = transition_s
        self.face = Face("neutral")
        self._frames: list[np.ndarray] = []
        self._since = 0.0

    def show(self, face: Face, now: float) -> None:
        if face == self.face:
            return
        if face.emotion != self.face.emotion and self.transition_s > 0:
            self._frames = self.library.transition(self.face, face)
            self._since = now
        else:
            self._frames = []
        self.face = face

    def frame(self, now: float) -> tuple[np.ndarray, bool]:
        """The frame for `now`, and whether a transition is still playing."""
        if self._frames:
            k = int((now - self._since) / self.transition_s * len(self._frames))
            if k < len(self._frames) - 1:
                return self._frames[max(0, k)], True
            self._frames = []
        return self.library.frame(self.face), False
