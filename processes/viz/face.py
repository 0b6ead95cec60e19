"""The robot's face as JPEG for the Foxglove `/face` channel, each face encoded once."""

from __future__ import annotations

import cv2

from placemate.faces.library import Face, FaceLibrary

# Small enough to cost little per recording, large enough to read the expression.
FACE_SIZE = (240, 280)
JPEG_QUALITY = 80


class FaceJpegs:
    """(emotion, degree) -> JPEG bytes of the face library's frame, kept after the first."""

    def __init__(self, size: tuple[int, int] = FACE_SIZE) -> None:
        self.library = FaceLibrary(size)
        self._jpegs: dict[tuple[str, int], bytes] = {}

    def __call__(self, emotion: str, degree: int) -> bytes:
        key = (emotion, degree)
        jpeg = self._jpegs.get(key)
        if jpeg is None:
            ok, buf = cv2.imencode(".jpg", self.library.frame(Face(emotion, degree)),
                                   [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
            if not ok:
                raise RuntimeError(f"cannot encode the {emotion} face at degree {degree} as JPEG")
            jpeg = buf.tobytes()
            self._jpegs[key] = jpeg
        return jpeg
