"""The `mic` speech driver: a live microphone through PortAudio (`sounddevice`).

The device is chosen by name (a case-insensitive part of it) or index; a missing one is an
error that lists the input devices there are. Audio is captured at the device's rate,
converted to 16 kHz, split into utterances by voice activity and recognised as it comes
(the same `Stream` as the `wav` driver). Each utterance carries the wall-clock span of its
speech (`CaptureClock`: when the sound reached the microphone, not when it was read), so the
speech process drops what was heard while the robot itself spoke (the own-voice guard).
When the device fails (unplugged, the sound server gone) the driver closes it, says so,
and opens it again every `retry` seconds until it is back.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from placemate.drivers.speech import Heard, MicSpeechConfig, SceneInfo
from placemate.drivers.speech.listening import Listening
from placemate.drivers.speech.recognizer import RATE, Hearing

BLOCK_S = 0.03  # audio read per call
CLOCK_SLEW = 0.001  # s per s of audio the capture clock may move later (the device's clock drifts)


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


class CaptureClock:
    """The wall-clock time (UNIX s) of a capture's first sample. A stream's first read can
    return a second or more after it opened (a sound server fills its buffer first), so the
    time it opened is not it. Each read says its newest sample reached the device no later
    than `latency` before the read returned, less what is still waiting to be read; the
    earliest such estimate is the one least delayed by scheduling. It may move later by
    `CLOCK_SLEW` (the device's clock drifts against the system's), and at once when audio
    was lost (an overflow). It is never before the stream was opened (less its latency):
    a device that delivers faster than real time (a file) would otherwise date its audio
    ever earlier, and later utterances before earlier ones."""

    def __init__(self, rate: int, latency: float, opened: float) -> None:
        self.rate = rate
        self.latency = latency
        self.earliest = opened - latency
        self.samples = 0  # read so far, at the device's rate
        self.first: float | None = None

    def read(self, samples: int, waiting: int, overflowed: bool, now: float) -> None:
        self.samples += samples
        estimate = max(self.earliest, now - self.latency - (self.samples + waiting) / self.rate)
        if self.first is None or overflowed:
            self.first = estimate
        else:
            self.first = min(self.first + CLOCK_SLEW * samples / self.rate, estimate)

    def wall(self, seconds: float) -> float:
        """The wall-clock time of the audio `seconds` into the capture."""
        assert self.first is not None, "no audio read yet"
        return self.first + seconds


class MicSpeech(Listening):
    config: MicSpeechConfig
    thread_name = "speech-mic"

    def __init__(self, config: MicSpeechConfig, scene: SceneInfo, cache_dir: Path | None,
                 log: logging.Logger) -> None:
        self.sd = _sounddevice()
        self.device = find_device(self.sd, config.device)
        super().__init__(config, scene, cache_dir, log)
        self.opened = 0  # times the device was opened (1 + recoveries)
        self.frames = 0  # 16 kHz samples heard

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
        opened = time.time()
        with self.sd.InputStream(device=self.device, channels=1, samplerate=rate, dtype="int16",
                                 blocksize=block) as stream:
            self.opened += 1
            self.log.info("microphone %r open at %d Hz%s", info["name"], rate,
                          " (converted to 16 kHz)" if rate != RATE else "")
            clock = CaptureClock(rate, float(stream.latency), opened)
            speech = self.recognizer.stream()
            begun = 0.0  # s into the capture where `speech` (a fresh stream counts from 0) began
            n = speech.frame_samples
            buf = np.zeros(0, dtype=np.int16)
            while not self._stop.is_set():
                data, overflowed = stream.read(block)
                clock.read(len(data), stream.read_available, overflowed, time.time())
                if overflowed:
                    self.log.warning("microphone overflow: audio was lost")
                buf = np.concatenate([buf, resample(data[:, 0])])
                while len(buf) >= n:
                    frame, buf = buf[:n], buf[n:]
                    self.frames += n
                    h = speech.push(frame.astype("<i2").tobytes())
                    if h is not None:
                        on_heard(_heard(h, speech.endpointer.speech_start, begun, clock))
                if not speech.in_utterance and self.rebuilt():
                    begun += speech.seconds
                    speech = self.recognizer.stream()


def _heard(h: Hearing, speech_start: float, begun: float, clock: CaptureClock) -> Heard:
    """The span is the speech's, from the endpointer: the decoder's audio reaches up to a
    second further back (its pre-roll), which must not make an answer given right after the
    robot spoke look like the robot's own voice."""
    start = begun + min(max(h.start, speech_start), h.end)
    end = begun + max(h.start, h.end)
    return Heard(h.text, h.confidence, clock.wall(start), clock.wall(end), time.monotonic(),
                 h.rejected, h.answer_ok, h.check)
