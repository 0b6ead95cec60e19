"""Offline speech recognition with pocketsphinx and its bundled US English model.

The vocabulary is the parser's words plus the scene's object names; the language model is
built from generated sentences at start-up and cached in the run folder. Speech outside the
vocabulary is told apart by a second decoder that hears free phone sequences: when the
best sentence of the vocabulary scores far below them, the utterance is rejected. Audio is
16 kHz mono 16-bit; anything else is converted first. Long audio is split into utterances
by an endpointer (`endpointer.py`: pocketsphinx's own by default here, the Silero VAD as the
drivers choose it).

Utterances are decoded while they are being heard (the decoder is fed frame by frame),
so at the end of speech only the final search remains: that keeps latency low.
"""

from __future__ import annotations

import hashlib
import logging
import math
import os
import wave
from collections import deque
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pocketsphinx

from placemate.drivers.speech.endpointer import RATE as RATE  # re-exported: every recogniser hears it
from placemate.drivers.speech.endpointer import PocketsphinxEndpointer, SileroEndpointer
from placemate.drivers.speech.lm import arpa, template_words, training_sentences
from placemate.runtime.vocabulary import tokens, words_of

CMN_SHIFT = 4.0  # change of the running cepstral mean's c0 that calls for a second pass
log = logging.getLogger("placemate.speech.recognizer")


@dataclass(frozen=True)
class RecognizerConfig:
    """How the recogniser hears. An utterance is rejected as out of vocabulary when its best
    sentence scores more than `oov_margin` per 10 ms frame (in pocketsphinx's log units)
    below the best free phone sequence, or when its posterior is below `min_confidence`
    (measured: a poor test, so 0 by default)."""

    oov_margin: float = 18.0
    min_confidence: float = 0.0
    vad_mode: int = 2  # pocketsphinx Vad aggressiveness 0..3
    vad_window: float = 0.3  # seconds of (non-)speech to switch state
    vad_ratio: float = 0.9  # share of the window that must agree
    beam: float = 1e-48
    lw: float = 6.5
    topn: int = 8  # Gaussians per codebook scored per frame (pocketsphinx's default: 4)
    phone_beam: float = 1e-20  # the phone decoder only scores: a narrower beam is enough
    phone_lw: float = 2.0  # weight of the bundled phone trigram model
    bare_words: bool = False  # the language model also holds single direction words ("left")
    # what pocketsphinx does after the utterance's end: its flat-lexicon search (p50 55 ms),
    # and a second decoding when the channel mean moved (`CMN_SHIFT`, 300 ms and more); a
    # little more accurate, and the answer check goes without both (docs/speech.md)
    second_passes: bool = True
    endpointer: str = "pocketsphinx"  # or "silero" (endpointer.py): where utterances end
    vad_threshold: float = 0.5  # silero: speech probability that starts speech
    vad_silence: float = 0.3  # silero: s without speech that end an utterance
    vad_pause: float = 0.064  # silero: s without speech that may end it (a transcriber decodes ahead)


@dataclass(frozen=True)
class Hearing:
    """One recognised utterance: text (words of the vocabulary), its posterior confidence,
    its span in seconds from the audio's start, and whether it was accepted as speech in
    the vocabulary (`rejected` says why not). `answer_ok` is False when the recogniser is
    not sure enough of it to take a yes or a no from it; `check` is a second recogniser's
    text of the same audio, when it gave one: a yes or a no counts only if both hear it."""

    text: str
    confidence: float
    start: float
    end: float
    rejected: str = ""
    answer_ok: bool = True
    check: str | None = None

    @property
    def accepted(self) -> bool:
        return not self.rejected


def read_wav(path: str | Path) -> np.ndarray:
    """A WAV file as 16 kHz mono int16 samples (other rates and channel counts converted)."""
    p = Path(path)
    try:
        with wave.open(str(p), "rb") as w:
            rate, channels, width = w.getframerate(), w.getnchannels(), w.getsampwidth()
            raw = w.readframes(w.getnframes())
    except (wave.Error, EOFError) as e:
        raise ValueError(f"{p}: not a PCM WAV file ({e}); convert it, e.g. "
                         f"`sox IN -r 16000 -c 1 -b 16 {p.stem}.wav`") from None
    return to_16k_mono(raw, rate, channels, width, str(p))


def to_16k_mono(raw: bytes, rate: int, channels: int, width: int, where: str = "audio") -> np.ndarray:
    if width == 2:
        x = np.frombuffer(raw, dtype="<i2").astype(np.float32)
    elif width == 1:
        x = (np.frombuffer(raw, dtype=np.uint8).astype(np.float32) - 128.0) * 256.0
    elif width == 4:
        x = np.frombuffer(raw, dtype="<i4").astype(np.float32) / 65536.0
    else:
        raise ValueError(f"{where}: {8 * width}-bit samples are not supported; use 16-bit PCM")
    if channels > 1:
        x = x.reshape(-1, channels).mean(axis=1)
    if rate != RATE:
        from scipy.signal import resample_poly

        g = math.gcd(rate, RATE)
        x = resample_poly(x, RATE // g, rate // g).astype(np.float32)
    return np.clip(x, -32768, 32767).astype(np.int16)


def _pronunciations(words: set[str], dict_path: str) -> dict[str, list[str]]:
    """The lines of the bundled dictionary for `words` (alternates "word(2)" included)."""
    out: dict[str, list[str]] = {}
    with open(dict_path, encoding="utf-8") as f:
        for line in f:
            head, _, phones = line.partition(" ")
            base = head.split("(", 1)[0]
            if base in words:
                out.setdefault(base, []).append(phones.strip())
    return out


class Recognizer:
    """pocketsphinx with a scene-specific vocabulary and language model, and a free phone
    decoder beside it that tells speech outside the vocabulary apart."""

    def __init__(self, objects: Sequence[str], synonyms: Mapping[str, str] | None,
                 config: RecognizerConfig, cache_dir: Path | None = None) -> None:
        self.config = config
        model = pocketsphinx.get_model_path()
        hmm = os.path.join(model, "en-us", "en-us")
        cmudict = os.path.join(model, "en-us", "cmudict-en-us.dict")
        wanted = words_of(objects, synonyms) | template_words()
        prons = _pronunciations(wanted, cmudict)
        sents = training_sentences(list(objects), synonyms, bare_words=config.bare_words)
        sents = [[w for w in s if w in prons] for s in sents]
        named = {w for name in [*objects, *(synonyms or {})] for w in tokens(name) if w != ","}
        missing = sorted(w for w in named if w not in prons)
        if missing:
            log.warning("no pronunciation for %s in the bundled dictionary: the recogniser "
                        "cannot hear them (use a synonym it knows)", ", ".join(missing))
        self.vocabulary = frozenset(prons)
        entries = [f"{w} {p}" if i == 0 else f"{w}({i + 1}) {p}"
                   for w in sorted(prons) for i, p in enumerate(prons[w])]
        dict_text = "\n".join(entries) + "\n"
        lm_text = arpa(sents, prons)
        key = hashlib.sha256((dict_text + lm_text).encode()).hexdigest()[:16]
        folder = cache_dir if cache_dir is not None else Path(".placemate") / "cache" / "speech"
        folder.mkdir(parents=True, exist_ok=True)
        dict_file = folder / f"vocab-{key}.dict"
        lm_file = folder / f"lm-{key}.arpa"
        for path, text in ((dict_file, dict_text), (lm_file, lm_text)):
            if not path.exists():
                tmp = path.with_name(f".{path.name}.{os.getpid()}")
                tmp.write_text(text)
                os.replace(tmp, path)
        self._words_args = dict(hmm=hmm, dict=str(dict_file), lm=str(lm_file), samprate=RATE,
                                beam=config.beam, lw=config.lw, topn=config.topn, fwdflat=config.second_passes,
                                loglevel="FATAL")
        self._phones_args = dict(hmm=hmm, allphone=os.path.join(model, "en-us", "en-us-phone.lm.bin"),
                                 samprate=RATE, beam=config.phone_beam, pbeam=config.phone_beam,
                                 lw=config.phone_lw, topn=config.topn, loglevel="FATAL")
        self.decoder = pocketsphinx.Decoder(**self._words_args)
        self.phones = pocketsphinx.Decoder(**self._phones_args)
        self._batch: tuple[pocketsphinx.Decoder, pocketsphinx.Decoder] | None = None
        self.redecoded = 0
        self._audio: list[bytes] = []
        self._cmn_before = 0.0

    # --- one utterance, fed incrementally ---

    def begin(self) -> None:
        self._audio = []
        self._cmn_before = self._cmn0()
        self.decoder.start_utt()
        self.phones.start_utt()

    def feed(self, pcm: bytes) -> None:
        self._audio.append(pcm)
        self.decoder.process_raw(pcm, full_utt=False)
        self.phones.process_raw(pcm, full_utt=False)

    def _batch_decoders(self) -> tuple[pocketsphinx.Decoder, pocketsphinx.Decoder]:
        if self._batch is None:
            self._batch = (pocketsphinx.Decoder(**self._words_args),
                           pocketsphinx.Decoder(**self._phones_args))
        return self._batch

    def _cmn0(self) -> float:
        return float(self.decoder.get_cmn().split(",", 1)[0])

    def finish(self, start: float = 0.0, end: float = 0.0) -> Hearing | None:
        """End the utterance; None when no word was heard.

        The decoders normalise the channel with a running cepstral mean. When that mean
        moved a lot during the utterance (the first one, or a new level or microphone), the
        utterance was decoded against the wrong mean: it is decoded once more with the new
        one (`CMN_SHIFT`, with `second_passes`; a loud 1 s "right" is missed without this)."""
        self.decoder.end_utt()
        self.phones.end_utt()
        words, phones = self.decoder, self.phones
        if self.config.second_passes and abs(self._cmn0() - self._cmn_before) > CMN_SHIFT:
            # Decoders that only ever see whole utterances normalise each by its own mean.
            self.redecoded += 1
            words, phones = self._batch_decoders()
            audio = b"".join(self._audio)
            for d in (words, phones):
                d.start_utt()
                d.process_raw(audio, full_utt=True)
                d.end_utt()
            self.decoder.set_cmn(words.get_cmn())
            self.phones.set_cmn(phones.get_cmn())
        self._audio = []
        hyp, free = words.hyp(), phones.hyp()
        text = hyp.hypstr.split() if hyp is not None else []
        if not text:
            return None
        confidence = float(min(1.0, max(0.0, hyp.prob)))
        rejected = ""
        gap = self._below_phones(words, hyp, free)
        if gap > self.config.oov_margin:
            rejected = f"out of vocabulary ({gap:.0f} per frame below free phones)"
        elif confidence < self.config.min_confidence:
            rejected = f"confidence {confidence:.3f} below {self.config.min_confidence}"
        return Hearing(" ".join(text), confidence, start, end, rejected)

    @staticmethod
    def _below_phones(words: pocketsphinx.Decoder, hyp: pocketsphinx.Hypothesis,
                      free: pocketsphinx.Hypothesis | None) -> float:
        """How much worse, per frame, the vocabulary's best sentence scores than the best
        free phone sequence (both scores acoustic and language model, in log units): speech
        in the vocabulary scores close to its phones, other speech far below them."""
        if free is None or hyp.score <= 0.0 or free.score <= 0.0:
            return 0.0  # nothing to compare (a score below the float range): accepted
        logmath = words.logmath
        gap = float(logmath.log(free.score) - logmath.log(hyp.score))
        return gap / max(1, int(words.n_frames()))

    def decode(self, pcm: bytes) -> Hearing | None:
        """A whole utterance at once."""
        self.begin()
        self.feed(pcm)
        return self.finish(0.0, len(pcm) / (2 * RATE))

    # --- long audio: split by voice activity ---

    def utterances(self, samples: np.ndarray) -> Iterator[Hearing]:
        """Every utterance in `samples`, split by the endpointer, decoded as heard."""
        stream = self.stream()
        pcm = samples.astype("<i2")
        step = stream.frame_samples
        for i in range(0, len(pcm), step):
            frame = pcm[i : i + step].tobytes()
            h = stream.push(frame) if i + step <= len(pcm) else stream.close(frame)
            if h is not None:
                yield h
        if len(pcm) % step == 0:
            h = stream.close(b"")
            if h is not None:
                yield h

    def stream(self) -> Stream:
        return Stream(self)


class Stream:
    """Frames in (as from a microphone), utterances out as soon as each one ends.

    The endpointer (`endpointer.py`) only decides where utterances start and end; the
    decoder gets the raw audio from `PREROLL` seconds before the start (the endpointer
    starts late, after some speech) until the end is detected. The pre-roll reaches back
    past the previous utterance's end (into the silence the endpointer waited for), never
    into its speech: an utterance that starts right after another must not lose its first
    word.

    A recogniser that transcribes whole utterances is also told when the speech paused
    (`pause`: the endpointer's `pause_frames` frames without speech, fewer than close the
    utterance) and when it went on (`resume`), so that it can decode the utterance up to
    its pause while the endpointer waits, and throw that away if the speech goes on. When
    that decode reads as a whole utterance (`ended`), the utterance closes at once, without
    the rest of the endpointer's silence.
    """

    PREROLL = 1.0

    def __init__(self, recognizer: Recognizer) -> None:
        c = recognizer.config
        self.recognizer = recognizer
        self.endpointer = (SileroEndpointer(c.vad_threshold, c.vad_silence, c.vad_pause)
                           if c.endpointer == "silero"
                           else PocketsphinxEndpointer(c.vad_mode, c.vad_window, c.vad_ratio))
        self.frame_samples = self.endpointer.frame_samples
        frames = int((self.endpointer.window + self.PREROLL) / self.endpointer.frame_length) + 1
        self.history: deque[tuple[float, bytes]] = deque(maxlen=frames)  # (start s, frame)
        self._pause: Callable[[], None] | None = getattr(recognizer, "pause", None)
        self._resume: Callable[[], None] | None = getattr(recognizer, "resume", None)
        self._ended: Callable[[], bool] | None = getattr(recognizer, "ended", None)
        self.silent = 0  # frames without speech in a row
        self.in_utterance = False
        self.start = 0.0
        self.speech_end = 0.0  # where the previous utterance's speech ended
        self.seconds = 0.0  # audio seen so far

    def push(self, frame: bytes) -> Hearing | None:
        """One frame of exactly `frame_samples` samples; a Hearing when an utterance ended."""
        self.history.append((self.seconds, frame))
        self.seconds += len(frame) / (2 * RATE)
        ep = self.endpointer
        speech = ep.process(frame)
        self.silent = 0 if ep.frame_speech else self.silent + 1
        rec = self.recognizer
        if not self.in_utterance:
            if not speech:
                return None
            self.in_utterance = True
            self.start = max(self.speech_end, ep.speech_start - self.PREROLL)
            rec.begin()
            rec.feed(b"".join(f for t, f in self.history if t >= self.start - 1e-6))
        else:
            rec.feed(frame)
            if self.silent == ep.pause_frames and self._pause is not None:
                self._pause()
            elif self.silent == 0 and self._resume is not None:
                self._resume()
            if (ep.in_speech and self.silent >= ep.pause_frames and self._ended is not None
                    and self._ended()):
                ep.end_speech(self.seconds - self.silent * ep.frame_length)
        if not ep.in_speech:
            return self._finish(ep.speech_end)
        return None

    def close(self, frame: bytes) -> Hearing | None:
        """The last (possibly short) frame of the stream."""
        if not self.in_utterance:
            return None
        if frame:
            self.seconds += len(frame) / (2 * RATE)
            self.recognizer.feed(frame)
        return self._finish(self.seconds)

    def _finish(self, end: float) -> Hearing | None:
        self.in_utterance = False
        end = end if end > self.start else self.seconds
        self.speech_end = end
        return self.recognizer.finish(self.start, end)
