"""The `text` speech driver: a transcript of timed lines, replayed on time.

    # seconds from the start, then what the person says
    1.5 to the left of the bowl
    4.0 yes

Lines must be in time order. Bad lines are errors naming the file and line.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from placemate.drivers.speech import Heard, TextSpeechConfig


def read_transcript(path: str | Path) -> list[tuple[float, str]]:
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"path: transcript {p} not found")
    lines: list[tuple[float, str]] = []
    for n, raw in enumerate(p.read_text(encoding="utf-8").splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        stamp, _, text = line.partition(" ")
        try:
            t = float(stamp)
        except ValueError:
            raise ValueError(f"{p}:{n}: a line is `SECONDS TEXT`, e.g. `1.5 yes`; got {raw!r}") from None
        if not t >= 0 or t == float("inf"):
            raise ValueError(f"{p}:{n}: the time must be a finite number of seconds >= 0; got {stamp}")
        if lines and t < lines[-1][0]:
            raise ValueError(f"{p}:{n}: lines must be in time order ({t} after {lines[-1][0]})")
        if not text.strip():
            raise ValueError(f"{p}:{n}: no text after the time")
        lines.append((t, text.strip()))
    if not lines:
        raise ValueError(f"{p}: no timed lines")
    return lines


class TextSpeech:
    def __init__(self, config: TextSpeechConfig, log: logging.Logger) -> None:
        self.config = config
        self.log = log
        self.lines = read_transcript(config.path)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def set_objects(self, objects: Sequence[str]) -> None:
        """Text needs no vocabulary."""

    def start(self, on_heard: Callable[[Heard], None]) -> None:
        self._thread = threading.Thread(target=self._run, args=(on_heard,), name="speech-text",
                                        daemon=True)
        self._thread.start()

    def _run(self, on_heard: Callable[[Heard], None]) -> None:
        t0 = time.monotonic()
        offset = 0.0
        while not self._stop.is_set():
            for t, text in self.lines:
                due = t0 + (offset + t) / self.config.speed
                if self._stop.wait(max(0.0, due - time.monotonic())):
                    return
                now = time.time()
                on_heard(Heard(text, 1.0, now, now, time.monotonic()))
            if not self.config.loop:
                self.log.info("transcript done (%d lines)", len(self.lines))
                return
            offset += self.lines[-1][0] + 1.0

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
