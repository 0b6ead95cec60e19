"""What the open-vocabulary recognisers (Whisper, Moonshine) share: the audio of one
utterance gathered while it is spoken and transcribed whole at its end, and the answer
check, in which pocketsphinx with the placing vocabulary hears the same utterance so that
a yes or a no a transcriber wrote can be confirmed (the speech process drops the answer
when pocketsphinx heard the opposite one). Both sit behind the same
begin/feed/finish/stream calls as `Recognizer`.

A speculative transcriber (Whisper) decodes an utterance while the endpointer waits for
the silence that closes it: the `Stream` says where the speech paused (a few frames without
speech; the endpointer closes only after a longer silence), the transcriber starts decoding
the audio up to there on a worker thread, and its text is the text of that audio. When the
speech goes on, that decode is thrown away and the next pause starts another. The others
decode the whole utterance once it has closed.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from placemate.drivers.speech.recognizer import RATE, Recognizer, RecognizerConfig, Stream
from placemate.runtime.vocabulary import AFFIRM, NO_HEARD_AS, PHRASES, tokens

# What may make an utterance a yes or a no: an answer's words in a row, "right" (by
# context), a word heard for a "no".
ANSWER_PHRASES = tuple(phrase for phrase, (kind, _) in PHRASES.items() if kind == AFFIRM)


def may_hold_answer(text: str) -> bool:
    """False only when the parser cannot find a yes or a no in `text`."""
    words = ["no" if w in NO_HEARD_AS else w for w in tokens(text)]
    return "right" in words or any(tuple(words[i : i + len(p)]) == p
                                   for p in ANSWER_PHRASES for i in range(len(words)))


def plain(text: str) -> str:
    """A transcriber's written text as the parser's words: lower case, sentence ends as
    commas (clause boundaries), other punctuation dropped ("Yes. Yes." -> "yes, yes")."""
    text = re.sub(r"[.!?;:]+", ",", text.lower())
    text = re.sub(r"[^a-z0-9', ]+", " ", text)
    text = re.sub(r"\s*,[\s,]*", ", ", text)
    return " ".join(text.split()).strip(", ")


# One decode ahead at a time for the whole process: they share the model and its threads.
_ahead = ThreadPoolExecutor(max_workers=1, thread_name_prefix="transcribe-ahead")


class Transcribing:
    """One utterance's audio and the pocketsphinx answer check (None: no check)."""

    speculative = False  # decode ahead (a subclass whose `finish` reads `transcribed`)

    def __init__(self, objects: Sequence[str], synonyms: Mapping[str, str] | None,
                 endpointer: RecognizerConfig, answer_check: bool, cache_dir: Path | None) -> None:
        self.config = endpointer  # what `Stream` reads
        self.vocabulary: frozenset[str] = frozenset()  # open: any word
        # The check must not wait on pocketsphinx's second passes after the close (p50 55 ms,
        # at times 300 ms more); without them the tuning parts gave the same answers
        # (docs/speech.md).
        self.checker = (Recognizer(objects, synonyms, dataclasses.replace(endpointer, second_passes=False),
                                   cache_dir) if answer_check else None)
        self._checking = False  # the checker is inside an utterance
        self._audio: list[bytes] = []
        self._bytes = 0  # of audio in this utterance
        self._paused_at: int | None = None  # bytes heard when the speech paused (no speech since)
        self._decoding: Future[Any] | None = None  # the decode of the audio up to the pause

    # pocketsphinx hears each utterance while it is spoken, so that at its end only its
    # final search remains; its result is only asked for when the text may hold an answer,
    # otherwise the utterance is closed unread at the next one's start.

    def begin(self) -> None:
        self.resume()
        self._audio = []
        self._bytes = 0
        if self.checker is not None:
            if self._checking:
                self.checker.finish()
            self.checker.begin()
            self._checking = True

    def feed(self, pcm: bytes) -> None:
        self._audio.append(pcm)
        self._bytes += len(pcm)
        if self.checker is not None:
            self.checker.feed(pcm)

    def pause(self) -> None:
        """The speech paused: the utterance may end here (`Stream`)."""
        if not self.speculative:
            return
        self._paused_at = self._bytes
        x = _floats(b"".join(self._audio))
        if x is not None:
            self._decoding = _ahead.submit(self.transcribe, x)

    def resume(self) -> None:
        """The speech went on: the pause was inside the utterance."""
        self._paused_at = None
        if self._decoding is not None:
            self._decoding.cancel()  # only stops it if it has not started: its result is dropped
            self._decoding = None

    def ended(self) -> bool:
        """The decode begun at the pause has finished and reads as a whole utterance: the
        stream may close the utterance now (`Stream`)."""
        d = self._decoding
        return d is not None and d.done() and not d.cancelled() and self.whole_utterance(d.result())

    def whole_utterance(self, decoded: Any) -> bool:
        """Whether a decode of the audio up to a pause reads as a finished utterance; a
        transcriber that cannot tell says no, and the endpointer's silence decides."""
        return False

    def take_audio(self) -> np.ndarray | None:
        """The utterance's audio (decoding ahead: up to its last pause), as floats (None if
        under 0.1 s), and a fresh buffer."""
        pcm = b"".join(self._audio)[: self._paused_at]
        self._audio = []
        self._paused_at = None
        return _floats(pcm)

    def transcribed(self, x: np.ndarray) -> Any:
        """`transcribe(x)`, from the decode begun at the pause when there is one (it had the
        same audio, `take_audio`)."""
        decoding, self._decoding = self._decoding, None
        return decoding.result() if decoding is not None else self.transcribe(x)

    def transcribe(self, x: np.ndarray) -> Any:
        raise NotImplementedError

    def answer_check(self, text: str, start: float, end: float) -> str | None:
        """What pocketsphinx heard, when `text` may hold an answer ("" if it heard nothing it
        accepts); None when there is nothing to check."""
        if self.checker is None or not may_hold_answer(text):
            return None
        return self.placing_sentence(start, end)

    def placing_sentence(self, start: float, end: float) -> str:
        """What pocketsphinx with the placing vocabulary heard in this utterance ("" if it
        accepts nothing); there must be a checker."""
        assert self.checker is not None
        second = self.checker.finish(start, end)
        self._checking = False
        return second.text if second is not None and second.accepted else ""

    decode = Recognizer.decode
    utterances = Recognizer.utterances

    def stream(self) -> Stream:
        return Stream(self)  # type: ignore[arg-type]


def _floats(pcm: bytes) -> np.ndarray | None:
    if len(pcm) < 2 * (RATE // 10):
        return None
    return np.frombuffer(pcm, dtype="<i2").astype(np.float32) / 32768.0
