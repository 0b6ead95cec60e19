"""Synthesised speech: espeak-ng speaks, sox converts to 16 kHz mono and makes noise.

Used by the `sim` driver with `audio = true`, the synthesised-speech test and the speech
benchmark. Needs the Debian packages espeak-ng and sox.
"""

from __future__ import annotations

import random
import shutil
import subprocess
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from placemate.runtime.messages import ROBOT_REF, Expression, Ref
from placemate.runtime.vocabulary import SPOKEN, sentence

RATE = 16000
# US English voices (the recogniser's model is US English), male and female: those of
# espeak-ng's variants the model understands (docs/speech.md has the per-voice figures;
# m2, m4, m7, m8, f1, f3, f4 and most named variants are much harder for it).
VOICES = ("en-us", "en-us+m1", "en-us+m5", "en-us+m6", "en-us+f2", "en-us+f5", "en-us+klatt2")
SPEEDS = (145, 165, 185)  # words per minute

# Every English voice espeak-ng ships (its gmw accents) and its standard numbered variants
# on en-us: the evaluation sets use all of them, none picked by score. (The mbrola voices
# need the separate mbrola package and are left out.)
ACCENTS = ("en-us", "en-gb", "en-gb-scotland", "en-gb-x-gbclan", "en-gb-x-rp", "en-gb-x-gbcwmd",
           "en-029", "en-us-nyc")
VARIANTS = (*(f"m{i}" for i in range(1, 9)), *(f"f{i}" for i in range(1, 6)), "klatt",
            *(f"klatt{i}" for i in range(2, 7)))
ALL_VOICES = (*ACCENTS, *(f"en-us+{v}" for v in VARIANTS))
ALL_SPEEDS = (130, 160, 190)
ALL_SNR_DB = (10.0, 15.0, 20.0, 25.0, 30.0)
# Disjoint parts of the evaluation set: different seeds (so different sentences and noise)
# and different halves of the unrelated sentences.
PARTS = {"tuning": 101, "reporting": 202}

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


PAD_S = 0.3  # s of silence (then noise) either side of a synthesised sample's speech


def with_noise(speech: np.ndarray, snr_db: float, kind: str = "pinknoise", seed: int = 0,
               pad_s: float = PAD_S) -> np.ndarray:
    """Speech padded with `pad_s` of silence each side, plus noise at `snr_db` (relative to
    the speech's power while it speaks)."""
    pad = np.zeros(int(pad_s * RATE))
    x = np.concatenate([pad, speech.astype(np.float64), pad])
    voiced = speech[np.abs(speech) > 50].astype(np.float64)
    power = float(np.mean(voiced**2)) if len(voiced) else 1.0
    x = x + noise(len(x), kind, seed) * np.sqrt(power / 10 ** (snr_db / 10))
    out: np.ndarray = np.clip(x, -32768, 32767).astype(np.int16)
    return out


SPEECH_END_LEVEL = 0.02  # of the clean speech's peak: below this after its last sound


def last_sound(speech: np.ndarray, level: float = SPEECH_END_LEVEL) -> float:
    """Seconds from the start of speech to its last sample louder than `level` of its peak
    (the synthesiser's own trailing silence is not speech; a recording's noise floor needs
    a higher level)."""
    amplitude = np.abs(speech.astype(np.float64))
    loud = np.nonzero(amplitude > level * amplitude.max())[0]
    return float(loud[-1] + 1) / RATE if len(loud) else 0.0


@dataclass(frozen=True)
class Sample:
    """One synthesised test utterance and the expression it should give; `speech_end` is
    the seconds from the audio's start to the speech's last sound."""

    text: str
    voice: str
    speed: int
    snr_db: float
    audio: np.ndarray
    expected: Expression
    speech_end: float


def synthesized_set(n: int, objects: Sequence[str], seed: int = 0, snr_db: Sequence[float] = (20.0, 15.0),
             voices: Sequence[str] = VOICES, speeds: Sequence[int] = SPEEDS,
             unrelated: int = 0, unrelated_texts: Sequence[str] = UNRELATED) -> list[Sample]:
    """n sentences built from the vocabulary (and `unrelated` ones that must give nothing),
    spoken in turn by every voice at every speed, with noise."""
    rng = random.Random(seed)
    pool = [Ref(d, ROBOT_REF) for d in SPOKEN.robot] + [
        Ref(d, o) for d in SPOKEN.objects for o in objects
    ]
    out: list[Sample] = []
    for i in range(n + unrelated):
        if i < n:
            answer = rng.choice([True, False, None])
            k = rng.choice([0, 1, 1, 2]) if answer is not None else rng.choice([1, 1, 2])
            refs = tuple(dict.fromkeys(rng.sample(pool, k)))
            text = sentence(answer, refs, SPOKEN, rng) or "yes"
            expected = Expression(text, answer, refs)
        else:
            text = unrelated_texts[(i - n) % len(unrelated_texts)]
            expected = Expression(text, None, ())
        voice = voices[i % len(voices)]
        speed = speeds[(i // len(voices)) % len(speeds)]
        snr = snr_db[i % len(snr_db)]
        speech = speak(text, voice, speed)
        audio = with_noise(speech, snr, seed=seed * 1000 + i)
        out.append(Sample(text, voice, speed, snr, audio, expected, PAD_S + last_sound(speech)))
    return out


def evaluation_set(part: str, n: int, objects: Sequence[str], unrelated: int) -> list[Sample]:
    """The tuning or reporting part of the synthesised evaluation set: every English voice,
    three speeds, pink noise at 10 to 30 dB SNR."""
    if part not in PARTS:
        raise ValueError(f"part: must be one of {', '.join(PARTS)}; got {part!r}")
    texts = UNRELATED[0::2] if part == "tuning" else UNRELATED[1::2]
    return synthesized_set(n, objects, seed=PARTS[part], snr_db=ALL_SNR_DB, voices=ALL_VOICES,
                           speeds=ALL_SPEEDS, unrelated=unrelated, unrelated_texts=texts)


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


def score(samples: Sequence[Sample], recognizer: Any, understand: Callable[[str], Expression]) -> Score:
    """Stream every sample through `recognizer` frame by frame, as a microphone would
    deliver it, turn what it accepts into an expression with `understand` (the speech
    process's parser), and compare with the expected expression (the answer and the set of
    references must both match)."""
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
                e = understand(h.text)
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
