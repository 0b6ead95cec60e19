"""Real recordings through the recogniser and the wav driver: yes, no, a loud "right", and
an unrelated sentence that must give nothing; long audio split by voice activity; other
sample rates and channel counts; `placemate hear --json`."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import threading
import wave
from pathlib import Path

import numpy as np
import pytest

from placemate.drivers.speech import Heard, SceneInfo, WavSpeechConfig, make_speech
from placemate.drivers.speech.recognizer import RATE, Hearing, Recognizer, RecognizerConfig, Stream, read_wav
from placemate.processes.speech.parser import parse
from placemate.runtime.config import TableConfig
from placemate.runtime.messages import ROBOT_REF, Ref

AUDIO = Path(__file__).resolve().parents[2] / "data" / "audio"
REPO = Path(__file__).resolve().parents[3]
OBJECTS = ("bowl", "fork", "spoon", "cup")
SYNONYMS = {"box": ROBOT_REF}

pytestmark = pytest.mark.timeout(60)


@pytest.fixture(scope="module")
def recognizer(tmp_path_factory: pytest.TempPathFactory) -> Recognizer:
    return Recognizer(OBJECTS, SYNONYMS, RecognizerConfig(), tmp_path_factory.mktemp("lm"))


def hear(recognizer: Recognizer, samples: np.ndarray) -> list[tuple[str, bool | None, tuple[Ref, ...]]]:
    """(text, affirm, refs) per accepted utterance; rejected ones as (text, None, ())."""
    out = []
    for h in recognizer.utterances(samples):
        e = parse(h.text, OBJECTS, SYNONYMS)
        out.append((h.text, e.affirm, e.refs) if h.accepted else (h.text, None, ()))
    return out


@pytest.mark.parametrize(
    ("clip", "affirm", "refs"),
    [
        ("tflm_yes_1000ms.wav", True, ()),
        ("tflm_no_1000ms.wav", False, ()),
        ("fc_right.wav", None, (Ref("right", ROBOT_REF),)),
        ("ps_forever_input_2_16k.wav", None, ()),
    ],
)
def test_real_recordings(recognizer: Recognizer, clip: str, affirm: bool | None,
                         refs: tuple[Ref, ...]) -> None:
    # every clip on a fresh recogniser: the first utterance is the hard one (channel mean)
    fresh = Recognizer(OBJECTS, SYNONYMS, RecognizerConfig(), recognizer_cache(recognizer))
    heard = hear(fresh, read_wav(AUDIO / clip))
    assert heard, f"nothing heard in {clip}"
    assert {(a, r) for _, a, r in heard} == {(affirm, refs)}, heard


def recognizer_cache(r: Recognizer) -> Path:
    return Path(r.decoder.get_config()["lm"]).parent


def test_unrelated_sentence_is_rejected_as_out_of_vocabulary(recognizer: Recognizer) -> None:
    (h,) = recognizer.utterances(read_wav(AUDIO / "ps_forever_input_2_16k.wav"))
    assert not h.accepted and "out of vocabulary" in h.rejected


def test_long_audio_is_split_into_utterances(recognizer: Recognizer) -> None:
    """right, yes, the unrelated sentence and no in one stream, a second of a quiet room's
    noise after each: four utterances, in order, the unrelated one rejected."""
    rng = np.random.default_rng(1)
    parts = []
    for clip in ("fc_right.wav", "tflm_yes_1000ms.wav", "ps_forever_input_2_16k.wav", "tflm_no_1000ms.wav"):
        parts += [read_wav(AUDIO / clip).astype(np.float64), rng.normal(0, 10, RATE)]
    samples = np.clip(np.concatenate(parts), -32768, 32767).astype(np.int16)
    fresh = Recognizer(OBJECTS, SYNONYMS, RecognizerConfig(), recognizer_cache(recognizer))
    heard = list(fresh.utterances(samples))
    assert [h.accepted for h in heard] == [True, True, False, True], [h.text for h in heard]
    expressions = [parse(h.text, OBJECTS, SYNONYMS) for h in heard if h.accepted]
    assert [(e.affirm, e.refs) for e in expressions] == [
        (None, (Ref("right", ROBOT_REF),)), (True, ()), (False, ())
    ], [h.text for h in heard]
    starts = [h.start for h in heard]
    assert starts == sorted(starts) and heard[-1].start > 7.0  # "no" starts at 8.4 s


class RecordingRecognizer:
    """Stands in for the recogniser behind a `Stream`: keeps the audio of each utterance."""

    config = RecognizerConfig()

    def __init__(self) -> None:
        self.fed: list[bytes] = []

    def begin(self) -> None:
        self.fed.append(b"")

    def feed(self, pcm: bytes) -> None:
        self.fed[-1] += pcm

    def finish(self, start: float, end: float) -> Hearing:
        return Hearing("heard", 1.0, start, end)


def test_an_utterance_right_after_another_keeps_its_start() -> None:
    """"yes" then "no" 0.2 s later: the endpointer closes "yes" only after its window of
    silence, when "no" may have begun; the pre-roll of "no" reaches back to where the speech
    of "yes" ended, so "no" is decoded from its first sound."""
    rng = np.random.default_rng(1)
    parts = [read_wav(AUDIO / "tflm_yes_1000ms.wav").astype(np.float64), rng.normal(0, 10, RATE // 5),
             read_wav(AUDIO / "tflm_no_1000ms.wav").astype(np.float64)]
    pcm = np.clip(np.concatenate(parts), -32768, 32767).astype("<i2")
    recognizer = RecordingRecognizer()
    stream = Stream(recognizer)  # type: ignore[arg-type]
    n = stream.frame_samples
    heard = [h for i in range(0, len(pcm) - n + 1, n) if (h := stream.push(pcm[i : i + n].tobytes()))]
    heard += [h for h in [stream.close(pcm[len(pcm) // n * n :].tobytes())] if h]
    assert len(heard) == 2
    first, second = heard
    assert second.start == first.end
    assert len(recognizer.fed[1]) / (2 * RATE) == pytest.approx(len(pcm) / RATE - second.start, abs=0.04)


@pytest.mark.skipif(shutil.which("sox") is None, reason="needs sox (apt-get install -y sox)")
def test_other_rates_and_stereo_are_converted(recognizer: Recognizer, tmp_path: Path) -> None:
    stereo = tmp_path / "yes_44k_stereo.wav"
    subprocess.run(["sox", str(AUDIO / "tflm_yes_1000ms.wav"), "-r", "44100", "-c", "2", str(stereo)],
                   check=True)
    with wave.open(str(stereo)) as w:
        assert (w.getframerate(), w.getnchannels()) == (44100, 2)
    samples = read_wav(stereo)
    assert abs(len(samples) - RATE) < 200
    assert [a for _, a, _ in hear(recognizer, samples)] == [True]


def test_not_a_wav_file_is_a_clear_error(tmp_path: Path) -> None:
    bad = tmp_path / "notes.wav"
    bad.write_text("not audio")
    with pytest.raises(ValueError, match="not a PCM WAV file.*sox"):
        read_wav(bad)


FOUR_CLIPS = ("fc_right.wav", "ps_forever_input_2_16k.wav", "tflm_no_1000ms.wav", "tflm_yes_1000ms.wav")


def test_wav_driver_plays_a_folder_of_clips(tmp_path: Path) -> None:
    clips = tmp_path / "clips"
    clips.mkdir()
    for name in FOUR_CLIPS:
        shutil.copy(AUDIO / name, clips / name)
    config = WavSpeechConfig(path=str(clips), realtime=False, recognizer="pocketsphinx")
    scene = SceneInfo(objects={o: (0.5, 0.5) for o in OBJECTS}, table=TableConfig(), synonyms=SYNONYMS)
    driver = make_speech(config, scene, tmp_path)
    heard: list[Heard] = []
    done = threading.Event()

    def on_heard(h: Heard) -> None:
        heard.append(h)
        if len(heard) == 4:
            done.set()

    driver.start(on_heard)
    try:
        assert done.wait(30), [h.text for h in heard]
    finally:
        driver.close()
    by_text = {h.text: h for h in heard}
    assert {"yes", "no", "right"} <= set(by_text)
    assert all(h.end >= h.start for h in heard)
    assert sum(1 for h in heard if h.rejected) == 1  # the unrelated sentence


def test_wav_driver_config_errors_name_the_field() -> None:
    with pytest.raises(ValueError, match="^path: "):
        WavSpeechConfig()
    with pytest.raises(ValueError, match="^vad_mode: "):
        WavSpeechConfig(path="x.wav", vad_mode=7)
    with pytest.raises(ValueError, match="^oov_margin: "):
        WavSpeechConfig(path="x.wav", oov_margin=0.0)
    scene = SceneInfo(objects={}, table=TableConfig())
    with pytest.raises(ValueError, match="^path: .*not found"):
        make_speech(WavSpeechConfig(path="/nonexistent/clips"), scene)


@pytest.mark.timeout(60)
def test_placemate_hear_json() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "placemate.app.cli", "hear", str(AUDIO / "tflm_yes_1000ms.wav"), "--json"],
        capture_output=True, text=True, cwd=REPO, timeout=50,
    )
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout.strip().splitlines()[-1]) == {"text": "yes", "affirm": True, "refs": []}
