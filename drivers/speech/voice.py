"""The robot's voice: espeak-ng speaks each question, to the sound device or to WAV files.

`device` plays through sox's `play` on the default sound device (ALSA's, which is the
PulseAudio server's when one runs); where there is none (no /dev/snd and no PulseAudio
server, or playing fails) it says so once and writes files instead. `files` writes one WAV
per question into the run folder. Speaking runs on the voice's own thread and never blocks
the process; `speaking` reports the intervals (UNIX seconds) the robot spoke in, so that
the process can drop its own voice if a microphone picked it up. An interval runs from
starting `play` until `play` has finished (it drains the device's buffer first), so the
device's output latency is inside it.
"""

from __future__ import annotations

import logging
import os
import queue
import re
import subprocess
import threading
import time
import wave
from collections import deque
from pathlib import Path

VOICE_MODES = ("device", "files", "off")
ECHO_MARGIN = 0.3  # s after the robot stops speaking that the room still rings


class Voice:
    def __init__(self, mode: str, out_dir: Path, voice_name: str = "en-us", speed: int = 160,
                 log: logging.Logger | None = None) -> None:
        if mode not in VOICE_MODES:
            raise ValueError(f"voice: must be one of {', '.join(VOICE_MODES)}; got {mode!r}")
        self.log = log or logging.getLogger("placemate.speech.voice")
        self.mode = mode
        self.out_dir = out_dir
        self.voice_name = voice_name
        self.speed = speed
        self.intervals: deque[tuple[float, float]] = deque(maxlen=32)
        self._lock = threading.Lock()
        self._queue: queue.Queue[tuple[str, str] | None] = queue.Queue(maxsize=16)
        self._thread: threading.Thread | None = None
        self.spoken = 0
        if mode == "off":
            return
        from placemate.drivers.speech.synth import require

        require("espeak-ng")
        if mode == "device" and not self._has_device():
            self.log.warning("no sound device: the robot's questions go to WAV files in %s", out_dir)
            self.mode = "files"
        self._thread = threading.Thread(target=self._run, name="speech-voice", daemon=True)
        self._thread.start()

    @staticmethod
    def _has_device() -> bool:
        """A sound card, or a PulseAudio server (named by PULSE_SERVER or at its usual socket),
        and sox's `play`."""
        import shutil

        card = Path("/dev/snd").is_dir() and any(Path("/dev/snd").iterdir())
        runtime = os.environ.get("XDG_RUNTIME_DIR")
        pulse = bool(os.environ.get("PULSE_SERVER")) or (
            runtime is not None and (Path(runtime) / "pulse" / "native").exists())
        return (card or pulse) and bool(shutil.which("play"))

    def say(self, text: str, tag: str) -> None:
        """Speak `text` (soon, on the voice's thread); `tag` names its file."""
        if self.mode == "off":
            return
        try:
            self._queue.put_nowait((text, tag))
        except queue.Full:
            self.log.warning("voice queue full; not saying %r", text)

    def speaking(self, start: float, end: float) -> bool:
        """Whether [start, end] overlaps the robot's own speech (plus the room's echo)."""
        with self._lock:
            return any(s <= end and start <= e + ECHO_MARGIN for s, e in self.intervals)

    def _run(self) -> None:
        while (item := self._queue.get()) is not None:
            text, tag = item
            try:
                self._speak(text, tag)
            except (OSError, subprocess.SubprocessError) as e:  # also a `play` that hung
                self.log.warning("could not speak %r: %s", text, e)

    def _speak(self, text: str, tag: str) -> None:
        wav = subprocess.run(
            ["espeak-ng", "-v", self.voice_name, "-s", str(self.speed), "--stdout", text],
            capture_output=True, check=True, timeout=30,
        ).stdout
        seconds = _duration(wav)
        start = time.time()
        if self.mode == "device":
            interval = (start, start + seconds)
            with self._lock:
                self.intervals.append(interval)
            played = subprocess.run(["play", "-q", "-t", "wav", "-"], input=wav,
                                    capture_output=True, timeout=30 + seconds)
            with self._lock:  # the sound lasted until `play` drained the device
                self.intervals.remove(interval)
                if played.returncode == 0:
                    self.intervals.append((start, max(start + seconds, time.time())))
            if played.returncode == 0:
                self.spoken += 1
                return
            self.log.warning("playing failed (%s); the robot's questions go to WAV files in %s",
                             played.stderr.decode(errors="replace").strip()[:200], self.out_dir)
            self.mode = "files"
        self.out_dir.mkdir(parents=True, exist_ok=True)
        safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", tag)[:80] or "question"
        path = self.out_dir / f"{safe}.wav"
        path.write_bytes(_fix_header(wav))
        self.spoken += 1

    def close(self) -> None:
        if self._thread is not None:
            self._queue.put(None)
            self._thread.join(timeout=5.0)


def _duration(wav: bytes) -> float:
    """Seconds of a WAV written to a pipe (its header's sizes are placeholders)."""
    rate = int.from_bytes(wav[24:28], "little") or 22050
    return max(0, len(wav) - 44) / (2 * rate)


def _fix_header(wav: bytes) -> bytes:
    """espeak-ng writing to stdout cannot seek back to fill in the sizes: rewrite them."""
    import io

    rate = int.from_bytes(wav[24:28], "little") or 22050
    out = io.BytesIO()
    with wave.open(out, "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(rate)
        w.writeframes(wav[44:])
    return out.getvalue()
