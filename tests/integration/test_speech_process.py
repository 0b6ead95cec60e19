"""The speech process on a real bus: the text, wav and sim drivers, the scene's object
names, the robot's voice written to files, and configuration errors at start-up."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from placemate.drivers.sim.person import PersonParams, SimulatedPerson
from placemate.runtime.grid import Grid
from placemate.runtime.messages import (
    ROBOT_REF,
    Action,
    Expression,
    Goal,
    Ref,
    Scenario,
    Scene,
    SceneObject,
    TrialControl,
    Utterance,
)
from tests.support.harness import System

pytestmark = pytest.mark.timeout(90)

AUDIO = Path(__file__).resolve().parents[1] / "data" / "audio"
TABLE = (1.135, 1.88)
GRID = (9, 15)
OBJECTS = {"bowl": (0.30, 0.45), "fork": (0.55, 0.95), "spoon": (0.80, 1.45), "cup": (0.25, 1.60)}
HAS_TTS = shutil.which("espeak-ng") is not None and shutil.which("sox") is not None


def centre(ix: int, iy: int) -> tuple[float, float]:
    return ((ix + 0.5) * TABLE[0] / GRID[0], (iy + 0.5) * TABLE[1] / GRID[1])


def test_text_driver_publishes_utterances_and_expressions(system: System, tmp_path: Path) -> None:
    talk = tmp_path / "talk.txt"
    talk.write_text("# a looped transcript\n0.2 yes\n0.4 to the left of the mug\n0.6 what a lovely day\n"
                    "0.8 near the plate\n")
    system.deploy["processes"]["speech"] = {"driver": "text", "path": str(talk), "loop": True,
                                            "planner_sources": ["planner", "test"],
                                            "synonyms": {"mug": "cup"}}
    system.start("speech")
    system.open()
    utterances = system.inbox(Utterance)
    expressions = system.inbox(Expression)
    system.wait_alive("speech")
    left = expressions.get(lambda e: e.text == "to the left of the mug", timeout=15)
    assert left.affirm is None and left.refs == (Ref("left", "cup"),)
    assert expressions.get(lambda e: e.text == "yes", timeout=5).affirm is True
    unrelated = expressions.get(lambda e: e.text == "what a lovely day", timeout=5)
    assert unrelated.affirm is None and unrelated.refs == ()
    # "plate" is not in the deploy file's scene: no reference...
    assert expressions.get(lambda e: e.text == "near the plate", timeout=5).refs == ()
    u = utterances.get(lambda u: u.text == "yes", timeout=5)
    assert u.confidence == 1.0 and u.end >= u.start > 0
    # ...until a scene message names it
    objects = (*(SceneObject(n, xy) for n, xy in OBJECTS.items()), SceneObject("plate", (0.5, 0.5)))
    system.publish(Scene(TABLE, GRID, objects, "box"))
    near = expressions.get(lambda e: e.text == "near the plate" and bool(e.refs), timeout=10)
    assert near.refs == (Ref("near", "plate"),)
    stats = system.stats("speech")
    assert stats["rejected_total"] == 0 and "plate" in stats["objects"]


@pytest.mark.parametrize("recognizer", ["whisper", "pocketsphinx"])
def test_wav_driver_recognises_the_real_recordings(system: System, tmp_path: Path,
                                                   recognizer: str) -> None:
    clips = tmp_path / "clips"
    clips.mkdir()
    for name in ("fc_right.wav", "ps_forever_input_2_16k.wav", "tflm_no_1000ms.wav", "tflm_yes_1000ms.wav"):
        shutil.copy(AUDIO / name, clips / name)
    system.deploy["processes"]["speech"] = {"driver": "wav", "path": str(clips), "realtime": False,
                                            "loop": True, "gap": 0.0, "recognizer": recognizer}
    system.start("speech")
    system.open()
    utterances = system.inbox(Utterance)
    expressions = system.inbox(Expression)
    system.wait_alive("speech", timeout=40)
    # Each loop plays the clips in name order: fc_right, ps_forever, tflm_no, tflm_yes.
    assert expressions.get(lambda e: e.text == "right", timeout=30).refs == (Ref("right", ROBOT_REF),)
    assert expressions.get(lambda e: e.text == "no", timeout=15).affirm is False
    assert expressions.get(lambda e: e.text == "yes", timeout=15).affirm is True
    # "feels like these days go on forever" (3.4 s, the only clip longer than 2 s) is published
    # as an utterance and says nothing about placing: pocketsphinx rejects it as outside its
    # vocabulary, Whisper writes the words said, which hold no answer and no reference.
    forever = utterances.get(lambda u: u.end - u.start > 2.0, timeout=15)
    if recognizer == "pocketsphinx":
        assert not [e for e in expressions.messages() if e.text == forever.text]
        assert system.stats("speech")["rejected"] >= 1
    else:
        assert forever.text == "feels like these days go on forever"
        said = expressions.get(lambda e: e.text == forever.text, timeout=15)
        assert said.affirm is None and said.refs == ()


def scenario(goal_cell: tuple[int, int], **person: float) -> Scenario:
    params = PersonParams(**person).to_mapping()
    return Scenario(goals=(Goal(centre(*goal_cell), 0),), seed=11, person=params)


def test_sim_driver_says_what_the_simulated_person_says(system: System) -> None:
    system.deploy["processes"]["speech"] = {"driver": "sim", "delay": 0.0,
                                            "planner_sources": ["planner", "test"]}
    system.start("speech")
    system.open()
    expressions = system.inbox(Expression)
    system.wait_alive("speech")
    sc = scenario((4, 7), p_answer=1.0, p_refer=1.0, p_attentive=1.0, p_compound=0.0)
    person = SimulatedPerson(sc, OBJECTS, Grid(TABLE, GRID))
    system.publish(TrialControl("start", 1, "GYR", "simple", sc))
    text0, answer0, refs0 = person.speech(0, None, None)
    assert text0 is not None
    first = expressions.get(lambda e: e.text == text0, timeout=10)
    assert (first.affirm, set(first.refs)) == (answer0, set(refs0))
    # The robot hovers away from the goal: the person says no and corrects it.
    hover = Action(trial=1, step=0, kind="hover", cell=(4, 2), xy=centre(4, 2), question="Here?")
    seen = len(expressions)
    system.publish(hover)
    text1, answer1, refs1 = person.speech(1, hover, hover.xy)
    assert answer1 is False and refs1 == (Ref("right", ROBOT_REF),)
    second = expressions.get(lambda e: e.text == text1, timeout=10, start=seen)
    assert (second.affirm, set(second.refs)) == (False, {Ref("right", ROBOT_REF)})
    # Another trial's actions are not answered: the next expression is the next trial's.
    before = len(expressions)
    system.publish(Action(trial=7, step=1, kind="hover", cell=(4, 7), xy=centre(4, 7), question="Here?"))
    system.publish(TrialControl("stop", 1, "GYR", "simple", None))
    system.publish(TrialControl("start", 3, "GYR", "simple", sc))
    expressions.get(lambda e: e.text == text0, timeout=10, start=before)
    assert [e.text for e in expressions.messages()[before:]][:1] == [text0]


@pytest.mark.skipif(not HAS_TTS, reason="needs espeak-ng and sox (apt-get install -y espeak-ng sox)")
def test_sim_driver_with_audio_runs_the_whole_speech_chain(system: System) -> None:
    system.deploy["processes"]["speech"] = {"driver": "sim", "audio": True, "delay": 0.0, "voice": "files",
                                            "planner_sources": ["planner", "test"]}
    system.start("speech")
    system.open()
    utterances = system.inbox(Utterance)
    expressions = system.inbox(Expression)
    system.wait_alive("speech", timeout=40)
    sc = scenario((4, 7), p_answer=1.0, p_refer=0.0)
    system.publish(TrialControl("start", 2, "GY", "simple", sc))
    on_goal = Action(trial=2, step=0, kind="hover", cell=(4, 7), xy=centre(4, 7),
                     question="Should I put the box here?")
    system.publish(on_goal)
    yes = expressions.get(lambda e: e.affirm is not None, timeout=30)
    assert yes.affirm is True, yes.text
    u = utterances.get(lambda u: u.text == yes.text, timeout=5)
    assert 0.0 < u.confidence <= 1.0 and u.end > u.start
    # The robot's question went to a WAV file in the run folder.
    for _ in range(100):  # each query is a round trip to the process
        if system.stats("speech")["voice_spoken"] >= 1:
            break
    wav = system.run_dir / "voice" / "trial2-step0.wav"
    out = subprocess.run(["soxi", "-D", str(wav)], capture_output=True, text=True, timeout=10)
    assert out.returncode == 0 and float(out.stdout) > 0.5, out.stderr


def test_missing_transcript_is_a_config_error_naming_the_key(system: System, tmp_path: Path) -> None:
    system.deploy["processes"]["speech"] = {"driver": "text", "path": str(tmp_path / "nope.txt")}
    p = system.start("speech")
    assert p.wait(timeout=30) == 2
    assert "processes.speech.path" in system.log_tail("speech")


def test_bad_driver_field_is_a_config_error(system: System) -> None:
    system.deploy["processes"]["speech"] = {"driver": "wav", "path": str(AUDIO), "vad_mode": 9}
    p = system.start("speech")
    assert p.wait(timeout=30) == 2
    assert "vad_mode" in system.log_tail("speech")
