"""The `mic` speech driver: a live microphone through PortAudio (`sounddevice`).

The device is chosen by name (a case-insensitive part of it) or index; a missing one is an
error that lists the input devices there are. Audio is captured at the device's rate,
converted to 16 kHz, split into utterances by voice activity and recognised as it comes
(the same `Stream` as the `wav` driver). Each utterance carries its wall-clock span, so the
speech process drops what was heard while the robot itself spoke (the own-voice guard).
When the device fails (unplugged, the sound server gone) the driver closes it, says so,
and opens it again every `retry` seconds until it is back.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from placemate.drivers.speech import Heard, MicSpeechConfig, SceneInfo, make_recognizer
from placemate.drivers.speech.recognizer import RATE, Hearing

BLOCK_S = 0.03  # audio read per call


def _sounddevice() -> Any:
    try:
        import sounddevice
    except (ImportError, OSError) as e:  # OSError: the PortAudio library is missing
        raise ValueError(
            f"driver: the mic driver needs the `mic` extra and PortAudio ({e}): "
            "pip install 'placemate[mic]'; apt-get install -y libportaudio2") from None
    return sounddevice


def input_devices(sd: Any) -> list[tuple[int, str]]:
    return [(i, d["name"]) for i, d in enumerate(sd.query_devices()) if d["max_input_channels"] > 0]


def find_device(sd: Any, wanted: str) -> int | None:
    """The index of the input device `wanted` names (index, or part of its name; "" = the
    system's default), or ValueError naming the devices there are."""
    devices = input_devices(sd)
    if not wanted:
        if not devices:
            raise ValueError("device: there is no input device at all")
        return None
    if wanted.isdigit() and int(wanted) in dict(devices):
        return int(wanted)
    matches = [i for i, name in devices if wanted.lower() in name.lower()]
    if len(matches) == 1:
        return matches[0]
    listed = "; ".join(f"{i} {name!r}" for i, name in devices) or "none"
    what = "several input devices match" if matches else "no input device matches"
    raise ValueError(f"device: {what} {wanted!r}; input devices: {listed}")


class Resampler:
    """Streaming rate conversion to 16 kHz: blocks are converted with the end of the
    previous ones in front, so block edges make no clicks."""

    def __init__(self, rate: int) -> None:
        g = math.gcd(rate, RATE)
        self.up, self.down = RATE // g, rate // g
        self.history = np.zeros(0, dtype=np.float32)
        self.keep = 32 * self.down  # input samples of context, a multiple of `down`
        self.pending = np.zeros(0, dtype=np.float32)

    def __call__(self, block: np.ndarray) -> np.ndarray:
        if self.up == self.down:
            return block.astype(np.int16)
        from scipy.signal import resample_poly

        x = np.concatenate([self.pending, block.astype(np.float32)])
        usable = len(x) // self.down * self.down
        x, self.pending = x[:usable], x[usable:]
        both = np.concatenate([self.history, x])
        y = resample_poly(both, self.up, self.down)
        skip = len(self.history) * self.up // self.down
        self.history = both[-self.keep:]
        out: np.ndarray = np.clip(y[skip : skip + usable * self.up // self.down], -32768, 32767)
        return out.astype(np.int16)


class MicSpeech:
    def __init__(self, config: MicSpeechConfig, scene: SceneInfo, cache_dir: Path | None,
                 log: logging.Logger) -> None:
        self.config = config
        self.log = log
        self.sd = _sounddevice()
        self.device = find_device(self.sd, config.device)
        self.synonyms = dict(scene.synonyms)
        self.cache_dir = cache_dir
        self.objects = tuple(scene.objects)
        self.recognizer = make_recognizer(config, self.objects, self.synonyms, cache_dir)
        self._lock = threading.Lock()
        self._new_objects: tuple[str, ...] | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.opened = 0  # times the device was opened (1 + recoveries)
        self.frames = 0  # 16 kHz samples heard

    def set_objects(self, objects: Sequence[str]) -> None:
        """A new scene: the vocabulary is rebuilt between utterances."""
        if tuple(objects) != self.objects:
            with self._lock:
                self._new_objects = tuple(objects)

    def start(self, on_heard: Callable[[Heard], None]) -> None:
        self._thread = threading.Thread(target=self._run, args=(on_heard,), name="speech-mic",
                                        daemon=True)
        self._thread.start()

    def _run(self, on_heard: Callable[[Heard], None]) -> None:
        while not self._stop.is_set():
            try:
                self._listen(on_heard)
            except self.sd.PortAudioError as e:
                self.log.warning("microphone lost (%s); trying again every %.1f s", e.args[0],
                                 self.config.retry)
            while not self._stop.wait(self.config.retry):
                try:
                    self._rescan()
                    break
                except (self.sd.PortAudioError, ValueError) as e:
                    self.log.debug("microphone still missing: %s", e)

    def _rescan(self) -> None:
        """PortAudio lists devices once per initialisation: start it again to see a device
        that came back."""
        self.sd._terminate()
        self.sd._initialize()
        self.device = find_device(self.sd, self.config.device)

    def _listen(self, on_heard: Callable[[Heard], None]) -> None:
        info = self.sd.query_devices(self.device, "input")
        rate = self.config.rate or int(info["default_samplerate"])
        block = max(1, int(rate * BLOCK_S))
        resample = Resampler(rate)
        with self.sd.InputStream(device=self.device, channels=1, samplerate=rate, dtype="int16",
                                 blocksize=block) as stream:
            self.opened += 1
            self.log.info("microphone %r open at %d Hz%s", info["name"], rate,
                          " (converted to 16 kHz)" if rate != RATE else "")
            wall0 = time.time()
            speech = self.recognizer.stream()
            n = speech.frame_samples
            buf = np.zeros(0, dtype=np.int16)
            while not self._stop.is_set():
                data, overflowed = stream.read(block)
                if overflowed:
                    self.log.warning("microphone overflow: audio was lost")
                buf = np.concatenate([buf, resample(data[:, 0])])
                while len(buf) >= n:
                    frame, buf = buf[:n], buf[n:]
                    self.frames += n
                    h = speech.push(frame.astype("<i2").tobytes())
                    if h is not None:
                        on_heard(_heard(h, wall0))
                if not speech.in_utterance:
                    speech = self._refreshed(speech)

    def _refreshed(self, speech: Any) -> Any:
        with self._lock:
            new, self._new_objects = self._new_objects, None
        if new is None:
            return speech
        self.objects = new
        self.recognizer = make_recognizer(self.config, new, self.synonyms, self.cache_dir)
        self.log.info("vocabulary rebuilt for objects %s", ", ".join(new))
        fresh = self.recognizer.stream()
        fresh.seconds = speech.seconds  # keep the clock of this capture
        fresh.speech_end = speech.seconds
        return fresh

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)


def _heard(h: Hearing, wall0: float) -> Heard:
    return Heard(h.text, h.confidence, wall0 + h.start, wall0 + max(h.start, h.end),
                 time.monotonic(), h.rejected, h.answer_ok, h.check)
