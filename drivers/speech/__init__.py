"""Speech drivers: where the person's words come from (DESIGN §1, speech).

Every driver delivers `Heard` utterances (text plus timing) from its own thread through
`on_heard`; the speech process parses them and publishes. `text` replays a timed
transcript, `wav` recognises audio files offline with pocketsphinx, `sim` speaks for the
simulated person (and, with `audio = true`, runs the whole chain: espeak-ng, noise,
pocketsphinx). Heavy imports (pocketsphinx, scipy) happen only inside `make_speech`.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

from placemate.runtime.config import DEPLOY_PATH, TableConfig
from placemate.runtime.messages import Action, TrialControl

VAD_MODES = (0, 1, 2, 3)


@dataclass(frozen=True)
class Heard:
    """One utterance as a driver heard it. `start`/`end` are UNIX seconds; `audio_end` is
    the monotonic time its last audio (or its transcript line) arrived, for latency;
    `rejected` says why the recogniser judged it outside the vocabulary ("" = accepted)."""

    text: str
    confidence: float
    start: float
    end: float
    audio_end: float
    rejected: str = ""


class SpeechDriver(Protocol):
    def start(self, on_heard: Callable[[Heard], None]) -> None: ...

    def set_objects(self, objects: Sequence[str]) -> None: ...

    def close(self) -> None: ...


@runtime_checkable
class PersonDriven(Protocol):
    """A driver that speaks for the simulated person: it needs the trial and the actions."""

    def on_trial(self, control: TrialControl) -> None: ...

    def on_action(self, action: Action) -> None: ...


def _check_recognition(vad_mode: int, vad_window: float, oov_margin: float,
                       min_confidence: float) -> None:
    if vad_mode not in VAD_MODES:
        raise ValueError(f"vad_mode: must be one of 0 (loose) .. 3 (strict); got {vad_mode}")
    if not 0.05 <= vad_window <= 2.0:
        raise ValueError(f"vad_window: must be within 0.05 .. 2.0 s; got {vad_window}")
    if not oov_margin > 0:
        raise ValueError(f"oov_margin: must be positive; got {oov_margin}")
    if not 0.0 <= min_confidence <= 1.0:
        raise ValueError(f"min_confidence: must be within 0 .. 1; got {min_confidence}")


@dataclass(frozen=True)
class TextSpeechConfig:
    """A transcript of timed lines, `SECONDS TEXT` (`1.5 to the left of the bowl`), times
    from the process's start; `#` starts a comment."""

    path: str = field(default="", metadata=DEPLOY_PATH)
    speed: float = 1.0  # replay speed factor
    loop: bool = False

    def __post_init__(self) -> None:
        if not self.path:
            raise ValueError('path: the text driver needs a transcript file: path = "talk.txt"')
        if not self.speed > 0:
            raise ValueError(f"speed: must be positive; got {self.speed}")


@dataclass(frozen=True)
class WavSpeechConfig:
    """Offline recognition of a WAV file or a folder of WAV clips (16 kHz mono; other
    rates and channel counts are converted), played as if live (`realtime`) or as fast as
    it decodes. Long audio is split into utterances by voice activity."""

    path: str = field(default="", metadata=DEPLOY_PATH)
    realtime: bool = True
    gap: float = 1.0  # s of silence between clips of a folder
    loop: bool = False
    oov_margin: float = 18.0  # reject an utterance scoring this much per frame below free phones
    min_confidence: float = 0.0  # reject below this posterior (measured: a poor test)
    vad_mode: int = 2  # 0 (loose) .. 3 (strict)
    vad_window: float = 0.3  # s of speech / silence that switch the endpointer

    def __post_init__(self) -> None:
        if not self.path:
            raise ValueError('path: the wav driver needs a WAV file or folder: path = "clips/"')
        if self.gap < 0:
            raise ValueError(f"gap: must be >= 0; got {self.gap}")
        _check_recognition(self.vad_mode, self.vad_window, self.oov_margin, self.min_confidence)


@dataclass(frozen=True)
class SimSpeechConfig:
    """The simulated person's speech: replies to each `planner/action` (DESIGN §6). With
    `audio = true` each sentence is spoken by espeak-ng, noise is added at `snr_db`, and
    pocketsphinx recognises it: the whole speech chain runs."""

    audio: bool = False
    delay: float = 0.2  # s from the robot's action to the person's reply
    voice_name: str = "en-us"  # espeak-ng voice of the person
    voice_speed: int = 165  # words per minute
    snr_db: float = 30.0
    oov_margin: float = 18.0
    min_confidence: float = 0.0
    vad_mode: int = 2
    vad_window: float = 0.3

    def __post_init__(self) -> None:
        if self.delay < 0:
            raise ValueError(f"delay: must be >= 0; got {self.delay}")
        if not 80 <= self.voice_speed <= 450:
            raise ValueError(
                f"voice_speed: must be within 80 .. 450 words a minute; got {self.voice_speed}"
            )
        _check_recognition(self.vad_mode, self.vad_window, self.oov_margin, self.min_confidence)


@dataclass(frozen=True)
class SceneInfo:
    """What drivers know of the scene: object names (for the vocabulary) and positions (for
    the simulated person), synonyms, and the table."""

    objects: Mapping[str, tuple[float, float]]
    table: TableConfig
    synonyms: Mapping[str, str] = field(default_factory=dict)


def recognizer_config(c: WavSpeechConfig | SimSpeechConfig) -> Any:
    from placemate.drivers.speech.recognizer import RecognizerConfig

    return RecognizerConfig(oov_margin=c.oov_margin, min_confidence=c.min_confidence,
                            vad_mode=c.vad_mode, vad_window=c.vad_window)


def make_speech(config: TextSpeechConfig | WavSpeechConfig | SimSpeechConfig, scene: SceneInfo,
                cache_dir: Path | None = None, log: logging.Logger | None = None) -> SpeechDriver:
    log = log or logging.getLogger("placemate.speech")
    if isinstance(config, TextSpeechConfig):
        from placemate.drivers.speech.text import TextSpeech

        return TextSpeech(config, log)
    if isinstance(config, WavSpeechConfig):
        from placemate.drivers.speech.wav import WavSpeech

        return WavSpeech(config, scene, cache_dir, log)
    if isinstance(config, SimSpeechConfig):
        from placemate.drivers.speech.sim import SimSpeech

        return SimSpeech(config, scene, cache_dir, log)
    raise ValueError(
        f"driver: no speech driver for {type(config).__name__}; choices: text, wav, sim"
    )
