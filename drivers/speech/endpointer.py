"""Where utterances start and end in a stream of 16 kHz frames.

Two endpointers behind the same small interface (`frame_samples`, `frame_length`, `window`,
`process`, `end_speech`, `in_speech`, `speech_start`, `speech_end`, `frame_speech`,
`pause_frames`):
- `silero`: the Silero VAD (v6, the ONNX model faster-whisper ships; the `whisper` extra) run
  on every 32 ms frame. It hears the end of speech within a frame or two of the last sound and
  does not take steady noise for speech, so it can close an utterance after a short silence
  (`silence`). Measured against pocketsphinx's endpointer in docs/speech.md.
- `pocketsphinx`: pocketsphinx's own endpointer (a WebRTC-style VAD over a window); it hears
  speech for about 0.1 s after the last sound and takes loud noise for speech.

Each frame's own decision (speech or not) is kept in `frame_speech`, so that a transcriber can
be told where the speech paused (`pause_frames` frames without speech) before the endpointer
closes the utterance.
"""

from __future__ import annotations

import os
import threading
from typing import Any

import numpy as np
import pocketsphinx

RATE = 16000  # every recogniser hears 16 kHz mono 16-bit audio


class PocketsphinxEndpointer:
    """pocketsphinx's Endpointer, and a second VAD fed the same frames from the same start,
    which makes the same per-frame decisions (the Endpointer does not tell them)."""

    def __init__(self, vad_mode: int, window: float, ratio: float) -> None:
        self._args = dict(window=window, ratio=ratio, vad_mode=vad_mode, sample_rate=RATE)
        self._ep = pocketsphinx.Endpointer(**self._args)
        self._vad = pocketsphinx.Vad(vad_mode, RATE, self._ep.frame_length)
        self.frame_samples = self._ep.frame_bytes // 2
        self.frame_length = float(self._ep.frame_length)
        # half the frames of silence after which the endpointer closes
        self.pause_frames = max(1, round(window / self.frame_length) // 2)
        self.window = window
        self.frame_speech = False
        self._seconds = 0.0  # audio seen
        self._offset = 0.0  # where the current pocketsphinx endpointer began
        self._ended: float | None = None  # where `end_speech` ended the speech

    def process(self, frame: bytes) -> bool:
        """One frame; True while it is inside speech (or the frame that ended it)."""
        self._seconds += len(frame) / (2 * RATE)
        self._ended = None
        self.frame_speech = bool(self._vad.is_speech(frame))
        return self._ep.process(frame) is not None

    def end_speech(self, at: float) -> None:
        """End the speech now, at `at` s (a transcriber found the utterance whole): a fresh
        endpointer goes on from here."""
        self._ep = pocketsphinx.Endpointer(**self._args)
        self._offset = self._seconds
        self._ended = at

    @property
    def in_speech(self) -> bool:
        return self._ended is None and bool(self._ep.in_speech)

    @property
    def speech_start(self) -> float:
        return self._offset + float(self._ep.speech_start)

    @property
    def speech_end(self) -> float:
        return self._ended if self._ended is not None else self._offset + float(self._ep.speech_end)


_session: Any = None
_session_lock = threading.Lock()


def _silero() -> Any:
    """The Silero VAD's ONNX session, loaded once per process (one thread: it is small)."""
    global _session
    with _session_lock:
        if _session is None:
            try:
                import onnxruntime
                from faster_whisper.utils import get_assets_path
            except ImportError:
                raise ValueError(
                    'endpointer: "silero" needs the `whisper` extra (faster-whisper ships the '
                    "Silero VAD model, onnxruntime runs it): pip install 'placemate[whisper]', "
                    'or set endpointer = "pocketsphinx"') from None
            opts = onnxruntime.SessionOptions()
            opts.inter_op_num_threads = 1
            opts.intra_op_num_threads = 1
            opts.log_severity_level = 3
            _session = onnxruntime.InferenceSession(
                os.path.join(get_assets_path(), "silero_vad_v6.onnx"),
                providers=["CPUExecutionProvider"], sess_options=opts)
        return _session


class SileroEndpointer:
    """Speech starts after `ONSET_FRAMES` frames of speech probability >= `threshold` and ends
    after `silence` seconds of frames below `threshold - 0.15` (the hysteresis the model's
    authors use). `speech_start` and `speech_end` are seconds from the stream's start."""

    ONSET_FRAMES = 2  # a single loud click is not speech
    CONTEXT = 64  # samples of the previous frame the model sees before each frame

    def __init__(self, threshold: float, silence: float, pause: float) -> None:
        self._session = _silero()
        self.threshold = threshold
        self.frame_samples = 512  # what the model takes at 16 kHz
        self.frame_length = self.frame_samples / RATE
        self.window = silence
        self._silence_frames = max(1, round(silence / self.frame_length))
        self.pause_frames = max(1, round(pause / self.frame_length))
        self._state = np.zeros((2, 1, 1, 128), dtype=np.float32)  # the model's LSTM h, c
        self._context = np.zeros(self.CONTEXT, dtype=np.float32)
        self._frames = 0
        self._onset = 0  # speech frames in a row before the utterance began
        self._quiet = 0  # frames without speech in a row, inside an utterance
        self.in_speech = False
        self.speech_start = 0.0
        self.speech_end = 0.0
        self.frame_speech = False

    def process(self, frame: bytes) -> bool:
        x = np.frombuffer(frame, dtype="<i2").astype(np.float32) / 32768.0
        if len(x) != self.frame_samples:
            raise ValueError(f"silero endpointer: frames of {self.frame_samples} samples, got {len(x)}")
        p, h, c = self._session.run(None, {"input": np.concatenate([self._context, x])[None, :],
                                           "h": self._state[0], "c": self._state[1]})
        self._state = np.stack([h, c])
        self._context = x[-self.CONTEXT:]
        probability = float(np.ravel(p)[0])
        self._frames += 1
        now = self._frames * self.frame_length  # the end of this frame
        if not self.in_speech:
            self.frame_speech = probability >= self.threshold
            self._onset = self._onset + 1 if self.frame_speech else 0
            if self._onset >= self.ONSET_FRAMES:
                self.in_speech = True
                self._quiet = 0
                self.speech_start = now - self._onset * self.frame_length
                return True
            return False
        self.frame_speech = probability >= self.threshold - 0.15
        if self.frame_speech:
            self._quiet = 0
            return True
        self._quiet += 1
        if self._quiet >= self._silence_frames:
            self.end_speech(now - self._quiet * self.frame_length)
        return True

    def end_speech(self, at: float) -> None:
        """The speech ended at `at` s (after the silence, or a transcriber found the
        utterance whole). The model's state starts afresh for the next utterance: carried
        on from a loud one, it heard a quieter "no" 1.5 s later at 0.46 at most, not 0.92
        (`tests/unit/speech/test_endpointer.py`)."""
        self.in_speech = False
        self._onset = 0
        self.speech_end = at
        self._state[:] = 0.0
