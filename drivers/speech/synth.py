"""Synthesised speech: espeak-ng speaks, sox converts to 16 kHz mono and makes noise.

Used by the `sim` driver with `audio = true`, the synthesised-speech test and the speech
benchmark. Needs the Debian packages espeak-ng and sox.
"""

from __future__ import annotations

import random
import shutil
import subprocess
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from placemate.processes.speech.phrases import OBJECT_TEMPLATES, ROBOT_TEMPLATES, sentence
from placemate.runtime.messages import ROBOT_REF, Expression, Ref

RATE = 16000
# US English voices (the recogniser's model is US English), male and female: those of
# espeak-ng's variants the model understands (docs/speech.md has the per-voice figures;
# m2, m4, m7, m8, f1, f3, f4 and most named variants are much harder for it).
VOICES = ("en-us", "en-us+m1", "en-us+m5", "en-us+m6", "en-us+f2", "en-us+f5", "en-us+klatt2")
SPEEDS = (145, 165, 185)  # words per minute

# Speech that has nothing to do with placing: must give no expression.
UNRELATED = (
    "feels like these days go on forever",
    "what time is the meeting tomorrow",
    "I would like a cup of coffee",
    "the weather is lovely this morning",
    "my brother lives in another country",
    "please call me when you get home",
    "we watched a movie yesterday evening",
    "there is nothing in the fridge",
    "the children are playing in the garden",
    "I forgot my keys at the office",
    "turn off the lights when you leave",
    "how was your weekend",
    "the train was late again",
    "I have to finish this report",
    "dinner is almost ready",
    "can you hear the music",
    "the dog is sleeping",
    "she bought a new car",
    "let me think about it for a moment",
    "this is a beautiful picture",
)


class MissingTool(RuntimeError):
    pass


def require(tool: str) -> str:
    path = shutil.which(tool)
    if path is None:
        raise MissingTool(f"{tool} is not installed; on Debian/Ubuntu: apt-get install -y {tool}")
    return path


def speak(text: str, voice: str = "en-us", speed: int = 165) -> np.ndarray:
    """`text` spoken by espeak-ng, as 16 kHz mono int16 samples."""
    wav = subprocess.run(
        [require("espeak-ng"), "-v", voice, "-s", str(speed), "--stdout", text],
        capture_output=True, check=True,
    ).stdout
    raw = subprocess.run(
        # -D: no dither, so that the same sentence gives the same samples on every run
        [require("sox"), "-D", "-t", "wav", "-", "-t", "raw", "-r", str(RATE), "-c", "1", "-b", "16",
         "-e", "signed-integer", "-"],
        input=wav, capture_output=True, check=True,
    ).stdout
    samples: np.ndarray = np.frombuffer(raw, dtype="<i2").copy()
    return samples


def noise(n: int, kind: str = "pinknoise", seed: int = 0) -> np.ndarray:
    """n samples of sox's noise (white/pink/brown), as float, unit RMS."""
    raw = subprocess.run(
        [require("sox"), "-R", "-n", "-t", "raw", "-r", str(RATE), "-c", "1", "-b", "16",
         "-e", "signed-integer", "-", "synth", f"{n}s", kind, "vol", "0.5"],
        capture_output=True, check=True,
    ).stdout
    x = np.frombuffer(raw, dtype="<i2").astype(np.float64)[:n]
    if len(x) < n:
        x = np.pad(x, (0, n - len(x)))
    # sox's generator is not seedable from the command line: shift it by the seed instead
    x = np.roll(x, seed * 7919 % max(1, n))
    rms = float(np.sqrt(np.mean(x**2))) or 1.0
    return x / rms


def with_noise(speech: np.ndarray, snr_db: float, kind: str = "pinknoise", seed: int = 0,
               pad_s: float = 0.3) -> np.ndarray:
    """Speech padded with `pad_s` of silence each side, plus noise at `snr_db` (relative to
    the speech's power while it speaks)."""
    pad = np.zeros(int(pad_s * RATE))
    x = np.concatenate([pad, speech.astype(np.float64), pad])
    voiced = speech[np.abs(speech) > 50].astype(np.float64)
    power = float(np.mean(voiced**2)) if len(voiced) else 1.0
    x = x + noise(len(x), kind, seed) * np.sqrt(power / 10 ** (snr_db / 10))
    out: np.ndarray = np.clip(x, -32768, 32767).astype(np.int16)
    return out


@dataclass(frozen=True)
class Sample:
    """One synthesised test utterance and the expression it should give."""

    text: str
    voice: str
    speed: int
    snr_db: float
    audio: np.ndarray
    expected: Expression


def synthesized_set(n: int, objects: Sequence[str], seed: int = 0, snr_db: Sequence[float] = (20.0, 15.0),
             voices: Sequence[str] = VOICES, speeds: Sequence[int] = SPEEDS,
             unrelated: int = 0) -> list[Sample]:
    """n sentences built from the vocabulary (and `unrelated` ones that must give nothing),
    spoken in turn by every voice at every speed, with noise."""
    rng = random.Random(seed)
    pool = [Ref(d, ROBOT_REF) for d in ROBOT_TEMPLATES] + [
        Ref(d, o) for d in OBJECT_TEMPLATES for o in objects
    ]
    out: list[Sample] = []
    for i in range(n + unrelated):
        if i < n:
            answer = rng.choice([True, False, None])
            k = rng.choice([0, 1, 1, 2]) if answer is not None else rng.choice([1, 1, 2])
            refs = tuple(dict.fromkeys(rng.sample(pool, k)))
            text = sentence(answer, refs, rng) or "yes"
            expected = Expression(text, answer, refs)
        else:
            text = UNRELATED[(i - n) % len(UNRELATED)]
            expected = Expression(text, None, ())
        voice = voices[i % len(voices)]
        speed = speeds[(i // len(voices)) % len(speeds)]
        snr = snr_db[i % len(snr_db)]
        audio = with_noise(speak(text, voice, speed), snr, seed=seed * 1000 + i)
        out.append(Sample(text, voice, speed, snr, audio, expected))
    return out


@dataclass
class Score:
    """How a recogniser and the parser did on a synthesised set."""

    correct: int = 0
    total: int = 0
    false_expressions: int = 0
    unrelated: int = 0
    audio_seconds: float = 0.0
    cpu_seconds: float = 0.0
    latencies: list[float] = field(default_factory=list)  # s from an utterance's last audio
    by_voice: dict[str, list[int]] = field(default_factory=dict)  # voice -> [correct, total]
    misses: list[tuple[Sample, str]] = field(default_factory=list)

    @property
    def accuracy(self) -> float:
        return self.correct / self.total if self.total else 0.0

    @property
    def false_expression_rate(self) -> float:
        return self.false_expressions / self.unrelated if self.unrelated else 0.0

    @property
    def rtf(self) -> float:
        return self.cpu_seconds / self.audio_seconds if self.audio_seconds else 0.0


def score(samples: Sequence[Sample], recognizer: Any, objects: Sequence[str]) -> Score:
    """Stream every sample through `recognizer` frame by frame, as a microphone would
    deliver it, parse what it accepts, and compare with the expected expression (the
    answer and the set of references must both match)."""
    from placemate.processes.speech.parser import parse

    out = Score()
    for s in samples:
        stream = recognizer.stream()
        n = stream.frame_samples
        pcm = s.audio.astype("<i2")
        affirm: bool | None = None
        refs: set[Ref] = set()
        heard: list[str] = []
        t_cpu = time.process_time()
        for i in range(0, len(pcm), n):
            frame = pcm[i : i + n].tobytes()
            t0 = time.perf_counter()
            h = stream.push(frame) if len(frame) == 2 * n else stream.close(frame)
            if h is None and i + n >= len(pcm) and len(frame) == 2 * n:
                h = stream.close(b"")
            if h is None:
                continue
            heard.append(h.text + (" (rejected)" if h.rejected else ""))
            if h.accepted:
                e = parse(h.text, objects)
                affirm = e.affirm if e.affirm is not None else affirm
                refs.update(e.refs)
            out.latencies.append(time.perf_counter() - t0)
        out.cpu_seconds += time.process_time() - t_cpu
        out.audio_seconds += len(pcm) / RATE
        expected = s.expected
        if expected.affirm is None and not expected.refs:
            out.unrelated += 1
            if affirm is not None or refs:
                out.false_expressions += 1
                out.misses.append((s, " | ".join(heard)))
            continue
        ok = affirm == expected.affirm and refs == set(expected.refs)
        out.total += 1
        out.correct += ok
        v = out.by_voice.setdefault(s.voice, [0, 0])
        v[0] += ok
        v[1] += 1
        if not ok:
            out.misses.append((s, " | ".join(heard)))
    return out
