"""Display drivers: where the face process's screens go.

`web` serves a page (for the robot's screen or any browser) that shows the screens
live; `file` writes them as PNG frames or an MP4. Each driver has one frozen config
dataclass; `make_display` imports the chosen driver's module only when it is chosen.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:
    import numpy as np

FILE_FORMATS = ("mp4", "png")


class Display(Protocol):
    """A sink for screens. `every_frame` says whether it wants a screen for every belief
    (a recording) or only the latest one whenever it changed (a live view)."""

    every_frame: bool

    def show(self, frame: np.ndarray, status: Mapping[str, Any]) -> None:
        """Take a new screen (BGR, uint8, never written to afterwards) and its caption data."""

    def close(self) -> None: ...


@dataclass(frozen=True)
class WebDisplayConfig:
    """A page at http://bind:port/ with the screen as an MJPEG stream and the status as text.

    `port = 0` picks a free port; the address in use is logged and written to
    `address_file` (default `<run dir>/<process>.url`)."""

    bind: str = "127.0.0.1"
    port: int = 8765
    jpeg_quality: int = 85
    address_file: str = ""

    def __post_init__(self) -> None:
        if not 0 <= self.port <= 65535:
            raise ValueError(f"port: must be 0..65535 (0 picks a free port); got {self.port}")
        if not 10 <= self.jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality: must be 10..100; got {self.jpeg_quality}")
        if not self.bind:
            raise ValueError("bind: give an address to listen on, e.g. 127.0.0.1")


@dataclass(frozen=True)
class FileDisplayConfig:
    """Screens to files: `format = "mp4"` one video (one frame per belief, played at
    `fps`), or `"png"` numbered frames in a folder. An empty `path` means
    `<run dir>/face.mp4` or `<run dir>/face-frames/`."""

    path: str = ""
    format: str = "mp4"
    fps: float = 10.0

    def __post_init__(self) -> None:
        if self.format not in FILE_FORMATS:
            raise ValueError(f"format: must be one of {', '.join(FILE_FORMATS)}; got {self.format!r}")
        if not 0.1 <= self.fps <= 240.0:
            raise ValueError(f"fps: must be 0.1..240; got {self.fps}")


def make_display(config: WebDisplayConfig | FileDisplayConfig, *, run_dir: Path, name: str = "face",
                 log: logging.Logger | None = None) -> Display:
    """The display a config describes (imports its module only now)."""
    log = log or logging.getLogger(f"placemate.{name}")
    if isinstance(config, WebDisplayConfig):
        from placemate.drivers.face.web import WebDisplay

        address_file = Path(config.address_file) if config.address_file else run_dir / f"{name}.url"
        return WebDisplay(config, address_file=address_file, log=log)
    if isinstance(config, FileDisplayConfig):
        from placemate.drivers.face.file import FileDisplay

        default = run_dir / ("face.mp4" if config.format == "mp4" else "face-frames")
        return FileDisplay(config, path=Path(config.path) if config.path else default, log=log)
    raise TypeError(f"driver: no display for {type(config).__name__}; use WebDisplayConfig or "
                    "FileDisplayConfig")
