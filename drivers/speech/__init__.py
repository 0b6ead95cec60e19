"""Speech drivers: where the person's words come from (docs/speech.md).

Every driver delivers `Heard` utterances (text plus timing) from its own thread through
`on_heard`; the speech process parses them and publishes. `text` replays a timed
transcript, `wav` recognises audio files offline (Whisper tiny.en by default, or Moonshine
tiny or pocketsphinx: `recognizer = "..."`), `mic` a live microphone, `sim` speaks for the
simulated person (and, with `audio = true`, runs the whole chain: espeak-ng, noise,
pocketsphinx). Heavy imports (pocketsphinx, faster-whisper, moonshine, scipy) happen only inside
`make_speech`.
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
# docs/speech.md compares them; "pocketsphinx-words": its language model also holds single
# direction words ("left")
RECOGNIZERS = ("whisper", "moonshine", "pocketsphinx", "pocketsphinx-words")
ENDPOINTERS = ("silero", "pocketsphinx")  # drivers/speech/endpointer.py


@dataclass(frozen=True)
class Heard:
    """One utterance as a driver heard it. `start`/`end` are UNIX seconds; `audio_end` is
    the monotonic time its last audio (or its transcript line) arrived, for latency;
    `rejected` says why the recogniser judged it outside the vocabulary ("" = accepted);
    `answer_ok` is False when it is not sure enough to take a yes or a no from it; `check`
    is a second recogniser's text of the same audio (a yes/no counts only if both hear it)."""

    text: str
    confidence: float
    start: float
    end: float
    audio_end: float
    rejected: str = ""
    answer_ok: bool = True
    check: str | None = None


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
    recognizer: str = "whisper"  # or "moonshine", "pocketsphinx", "pocketsphinx-words"
    # whisper's gate: reject below this average token log-probability / above this no-speech
    # probability; a yes/no needs at least min_answer_logprob
    min_logprob: float = -1.2
    max_no_speech: float = 0.6
    min_answer_logprob: float = -0.9
    answer_check: bool = True  # a yes/no must also be heard by pocketsphinx
    # pocketsphinx: reject an utterance scoring this much per frame below free phones
    oov_margin: float = 18.0
    min_confidence: float = 0.0  # reject below this posterior (measured: a poor test)
    # where utterances end: "silero" (the Silero VAD; the whisper extra) closes one after
    # `vad_silence` s without speech; "pocketsphinx" is its endpointer (`vad_mode`, `vad_window`)
    endpointer: str = "silero"
    vad_silence: float = 0.3
    vad_mode: int = 2  # 0 (loose) .. 3 (strict)
    vad_window: float = 0.3  # s of speech / silence that switch the endpointer

    def __post_init__(self) -> None:
        if not self.path:
            raise ValueError('path: the wav driver needs a WAV file or folder: path = "clips/"')
        if self.gap < 0:
            raise ValueError(f"gap: must be >= 0; got {self.gap}")
        _check_whisper(self.recognizer, self.max_no_speech, self.min_logprob, self.min_answer_logprob)
        _check_endpointer(self.endpointer, self.vad_silence)
        _check_recognition(self.vad_mode, self.vad_window, self.oov_margin, self.min_confidence)


def _check_endpointer(endpointer: str, vad_silence: float) -> None:
    if endpointer not in ENDPOINTERS:
        raise ValueError(f"endpointer: must be one of {', '.join(ENDPOINTERS)}; got {endpointer!r}")
    if not 0.1 <= vad_silence <= 2.0:
        raise ValueError(f"vad_silence: must be within 0.1 .. 2.0 s (longer than the 0.064 s pause "
                         f"a transcriber starts decoding at); got {vad_silence}")


def _check_whisper(recognizer: str, max_no_speech: float, min_logprob: float,
                   min_answer_logprob: float) -> None:
    if recognizer not in RECOGNIZERS:
        raise ValueError(f"recognizer: must be one of {', '.join(RECOGNIZERS)}; got {recognizer!r}")
    if not 0.0 <= max_no_speech <= 1.0:
        raise ValueError(f"max_no_speech: must be within 0 .. 1; got {max_no_speech}")
    if not min_logprob <= 0.0 or not min_answer_logprob <= 0.0:
        raise ValueError("min_logprob, min_answer_logprob: log-probabilities, must be <= 0; "
                         f"got {min_logprob}, {min_answer_logprob}")


@dataclass(frozen=True)
class MicSpeechConfig:
    """A live microphone (PortAudio, the `mic` extra): `device` by index or a part of its
    name ("" = the system's default input), captured at `rate` (0 = the device's default)
    and converted to 16 kHz; recognised as the `wav` driver does."""

    device: str = ""
    rate: int = 0
    retry: float = 1.0  # s between attempts to open a lost device again
    recognizer: str = "whisper"
    min_logprob: float = -1.2
    max_no_speech: float = 0.6
    min_answer_logprob: float = -0.9
    answer_check: bool = True
    oov_margin: float = 18.0
    min_confidence: float = 0.0
    endpointer: str = "silero"
    vad_silence: float = 0.3
    vad_mode: int = 2
    vad_window: float = 0.3

    def __post_init__(self) -> None:
        if not isinstance(self.device, str):
            object.__setattr__(self, "device", str(self.device))  # an index written as a number
        if self.rate != 0 and not 8000 <= self.rate <= 192000:
            raise ValueError(f"rate: must be 0 (the device's own) or 8000 .. 192000 Hz; got {self.rate}")
        if not self.retry > 0:
            raise ValueError(f"retry: must be positive; got {self.retry}")
        _check_whisper(self.recognizer, self.max_no_speech, self.min_logprob, self.min_answer_logprob)
        _check_endpointer(self.endpointer, self.vad_silence)
        _check_recognition(self.vad_mode, self.vad_window, self.oov_margin, self.min_confidence)


@dataclass(frozen=True)
class SimSpeechConfig:
    """The simulated person's speech: replies to each `planner/action`. With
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


def recognizer_config(c: WavSpeechConfig | MicSpeechConfig | SimSpeechConfig) -> Any:
    from placemate.drivers.speech.recognizer import RecognizerConfig

    if isinstance(c, SimSpeechConfig):
        return RecognizerConfig(oov_margin=c.oov_margin, min_confidence=c.min_confidence,
                                vad_mode=c.vad_mode, vad_window=c.vad_window)
    return RecognizerConfig(oov_margin=c.oov_margin, min_confidence=c.min_confidence,
                            vad_mode=c.vad_mode, vad_window=c.vad_window,
                            bare_words=c.recognizer == "pocketsphinx-words",
                            endpointer=c.endpointer, vad_silence=c.vad_silence)


def make_recognizer(c: WavSpeechConfig | MicSpeechConfig | SimSpeechConfig, objects: Sequence[str],
                    synonyms: Mapping[str, str], cache_dir: Path | None) -> Any:
    """The recogniser the config names, built for this scene's objects."""
    if isinstance(c, (WavSpeechConfig, MicSpeechConfig)) and c.recognizer == "whisper":
        from placemate.drivers.speech.whisper import WhisperConfig, WhisperRecognizer

        endpointer = recognizer_config(c)
        return WhisperRecognizer(objects, synonyms, WhisperConfig(
            min_logprob=c.min_logprob, max_no_speech=c.max_no_speech,
            min_answer_logprob=c.min_answer_logprob, answer_check=c.answer_check,
            endpointer=endpointer), cache_dir)
    if isinstance(c, (WavSpeechConfig, MicSpeechConfig)) and c.recognizer == "moonshine":
        from placemate.drivers.speech.moonshine import MoonshineConfig, MoonshineRecognizer

        endpointer = recognizer_config(c)
        return MoonshineRecognizer(objects, synonyms, MoonshineConfig(
            answer_check=c.answer_check, endpointer=endpointer), cache_dir)
    from placemate.drivers.speech.recognizer import Recognizer

    return Recognizer(objects, synonyms, recognizer_config(c), cache_dir)


def make_speech(config: TextSpeechConfig | WavSpeechConfig | MicSpeechConfig | SimSpeechConfig,
                scene: SceneInfo,
                cache_dir: Path | None = None, log: logging.Logger | None = None) -> SpeechDriver:
    log = log or logging.getLogger("placemate.speech")
    if isinstance(config, TextSpeechConfig):
        from placemate.drivers.speech.text import TextSpeech

        return TextSpeech(config, log)
    if isinstance(config, WavSpeechConfig):
        from placemate.drivers.speech.wav import WavSpeech

        return WavSpeech(config, scene, cache_dir, log)
    if isinstance(config, MicSpeechConfig):
        from placemate.drivers.speech.mic import MicSpeech

        return MicSpeech(config, scene, cache_dir, log)
    if isinstance(config, SimSpeechConfig):
        from placemate.drivers.speech.sim import SimSpeech

        return SimSpeech(config, scene, cache_dir, log)
    raise ValueError(
        f"driver: no speech driver for {type(config).__name__}; choices: text, wav, mic, sim"
    )
