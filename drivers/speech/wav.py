"""The `wav` speech driver: offline recognition of a WAV file or a folder of clips.

Each file is streamed through the recogniser frame by frame (at the pace of real time with
`realtime = true`, as a microphone would deliver it), split into utterances by voice
activity, and every utterance goes out as soon as its end is detected.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from placemate.drivers.speech import Heard, SceneInfo, WavSpeechConfig
from placemate.drivers.speech.listening import Listening
from placemate.drivers.speech.recognizer import RATE, Hearing, read_wav


def audio_files(path: str | Path) -> list[Path]:
    p = Path(path)
    if p.is_dir():
        files = sorted(f for f in p.iterdir() if f.suffix.lower() == ".wav")
        if not files:
            raise ValueError(f"path: no .wav files in {p}")
        return files
    if not p.is_file():
        raise ValueError(f"path: {p} not found (a WAV file or a folder of them)")
    return [p]


class WavSpeech(Listening):
    config: WavSpeechConfig
    thread_name = "speech-wav"

    def __init__(self, config: WavSpeechConfig, scene: SceneInfo, cache_dir: Path | None,
                 log: logging.Logger) -> None:
        self.files = audio_files(config.path)
        super().__init__(config, scene, cache_dir, log)

    def _run(self, on_heard: Callable[[Heard], None]) -> None:
        while not self._stop.is_set():
            for f in self.files:
                self.rebuilt()
                try:
                    samples = read_wav(f)
                except ValueError as e:
                    self.log.error("%s", e)
                    continue
                self._play(samples, on_heard)
                if self._stop.wait(self.config.gap if self.config.realtime else 0.0):
                    return
            if not self.config.loop:
                self.log.info("audio done (%d files)", len(self.files))
                return

    def _play(self, samples: np.ndarray, on_heard: Callable[[Heard], None]) -> None:
        pcm = samples.astype("<i2")
        stream = self.recognizer.stream()
        n = stream.frame_samples
        wall0, mono0 = time.time(), time.monotonic()
        for i in range(0, len(pcm), n):
            if self.config.realtime:
                due = mono0 + (i + n) / RATE
                if self._stop.wait(max(0.0, due - time.monotonic())):
                    return
            elif self._stop.is_set():
                return
            frame = pcm[i : i + n]
            h = stream.push(frame.tobytes()) if len(frame) == n else stream.close(frame.tobytes())
            if h is not None:
                on_heard(_heard(h, wall0))
        if len(pcm) % n == 0:
            h = stream.close(b"")
            if h is not None:
                on_heard(_heard(h, wall0))


def _heard(h: Hearing, wall0: float) -> Heard:
    return Heard(h.text, h.confidence, wall0 + h.start, wall0 + max(h.start, h.end),
                 time.monotonic(), h.rejected, h.answer_ok, h.check)
