"""The file display: every screen to an MP4 (OpenCV's VideoWriter) or to numbered PNGs.

Beside the screens goes an index, one JSON line per screen with its number and the
status it showed (trial, step, action, question, ...): `<name>.jsonl` next to an MP4,
`index.jsonl` inside a PNG folder. Each line is flushed as it is written, so the index
also tells how far a running recording has got.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from placemate.drivers.face import FileDisplayConfig


class FileDisplay:
    every_frame = True

    def __init__(self, config: FileDisplayConfig, *, path: Path, log: logging.Logger) -> None:
        self.config = config
        self.path = path
        self.log = log
        self.frames = 0
        self._writer: cv2.VideoWriter | None = None
        self._size: tuple[int, int] | None = None
        if config.format == "png":
            path.mkdir(parents=True, exist_ok=True)
            self.index_path = path / "index.jsonl"
        else:
            if path.suffix.lower() != ".mp4":
                raise ValueError(f"path: an mp4 recording needs a .mp4 file name; got {path}")
            path.parent.mkdir(parents=True, exist_ok=True)
            self.index_path = path.with_suffix(".jsonl")
        self._index = self.index_path.open("w")
        log.info("writing screens to %s (%s)", path, config.format)

    def _video(self, size: tuple[int, int]) -> cv2.VideoWriter:
        if self._writer is None:
            writer = cv2.VideoWriter(str(self.path), cv2.VideoWriter.fourcc(*"mp4v"), self.config.fps, size)
            if not writer.isOpened():
                raise OSError(f"path: OpenCV cannot write an MP4 at {self.path}")
            self._writer, self._size = writer, size
        elif size != self._size:
            raise ValueError(f"frame: {size} differs from the video's {self._size}")
        return self._writer

    def show(self, frame: np.ndarray, status: Mapping[str, Any]) -> None:
        h, w = frame.shape[:2]
        if self.config.format == "mp4":
            self._video((w, h)).write(frame)
        else:
            out = self.path / f"frame_{self.frames:06d}.png"
            if not cv2.imwrite(str(out), frame):
                raise OSError(f"path: cannot write {out}")
        self._index.write(json.dumps({"frame": self.frames, **status}) + "\n")
        self._index.flush()
        self.frames += 1

    def close(self) -> None:
        if self._writer is not None:
            self._writer.release()
            self._writer = None
        self._index.close()
        self.log.info("wrote %d screens to %s", self.frames, self.path)
