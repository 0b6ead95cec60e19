"""The selectable recognisers beside Whisper: Moonshine tiny (its model in the wheel, nothing
downloaded) and pocketsphinx with single direction words in its language model."""

from __future__ import annotations

from pathlib import Path

import pytest

from placemate.drivers.speech import WavSpeechConfig, make_recognizer
from placemate.drivers.speech.lm import BARE_WORDS, training_sentences
from placemate.drivers.speech.recognizer import Recognizer, read_wav
from placemate.runtime.messages import ROBOT_REF, Ref
from tests.support.speech import AUDIO, OBJECTS, SYNONYMS, understood

pytestmark = pytest.mark.timeout(120)


@pytest.fixture(scope="module")
def moonshine(tmp_path_factory: pytest.TempPathFactory) -> object:
    pytest.importorskip("moonshine_voice", reason="needs the moonshine extra: pip install 'placemate[moonshine]'")
    return make_recognizer(WavSpeechConfig(path=".", recognizer="moonshine"), OBJECTS, SYNONYMS,
                           tmp_path_factory.mktemp("cache"))


@pytest.mark.parametrize(
    ("clip", "affirm", "refs"),
    [
        ("tflm_yes_1000ms.wav", True, set()),
        ("tflm_no_1000ms.wav", False, set()),
        ("fc_right_0.wav", None, {Ref("right", ROBOT_REF)}),
        ("ps_forever_input_2_16k.wav", None, set()),
        ("fc_stop_0.wav", None, set()),
        ("fc_none_0.wav", None, set()),
    ],
)
def test_moonshine_on_real_recordings(moonshine: object, clip: str, affirm: bool | None,
                                      refs: set[Ref]) -> None:
    assert understood(moonshine, read_wav(AUDIO / clip)) == (affirm, refs)


def test_moonshine_model_ships_in_the_wheel(moonshine: object) -> None:
    import moonshine_voice

    package = Path(moonshine_voice.__file__).parent
    folder = Path(moonshine_voice.get_model_path("tiny-en"))
    assert folder.is_relative_to(package)  # inside the installed package: no download
    assert (folder / "encoder_model.ort").is_file() and (folder / "decoder_model_merged.ort").is_file()


def test_bare_direction_words_join_the_language_model_only_when_asked() -> None:
    plain = training_sentences(["cup"], None, n=1000, seed=1)
    bare = training_sentences(["cup"], None, n=1000, seed=1, bare_words=True)
    assert len(bare) == len(plain) == 1000
    alone = [s[0] for s in bare if len(s) == 1 and s[0] in BARE_WORDS]
    assert set(alone) == set(BARE_WORDS) and len(alone) >= 100
    assert not [s for s in plain if len(s) == 1 and s[0] in ("left", "front", "back")]


def test_pocketsphinx_words_is_selectable(tmp_path: Path) -> None:
    rec = make_recognizer(WavSpeechConfig(path=".", recognizer="pocketsphinx-words"), OBJECTS,
                          SYNONYMS, tmp_path)
    assert isinstance(rec, Recognizer) and rec.config.bare_words
    default = make_recognizer(WavSpeechConfig(path=".", recognizer="pocketsphinx"), OBJECTS,
                              SYNONYMS, tmp_path)
    assert isinstance(default, Recognizer) and not default.config.bare_words
    # a bare "right" is a direction, never a "yes"
    affirm, refs = understood(rec, read_wav(AUDIO / "fc_right.wav"))
    assert affirm is None and refs <= {Ref("right", ROBOT_REF)}
