"""The face library: 120 distinct, smoothly changing confusion frames; emotions; transitions."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from placemate.app.cli import main as placemate
from placemate.faces.draw import DESIGN_SIZE
from placemate.faces.library import (
    CONFUSION_DEGREES,
    TRANSITION_STEPS,
    Face,
    FaceLibrary,
    FacePlayer,
    contact_sheet,
)

pytestmark = pytest.mark.timeout(60)


def distance(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a.astype(np.int16) - b.astype(np.int16)).mean())


@pytest.fixture(scope="module")
def small() -> FaceLibrary:
    lib = FaceLibrary((256, 150))
    lib.warm()
    return lib


def test_frames_are_baxters_screen_size() -> None:
    img = FaceLibrary().confusion(60)
    assert img.shape == (DESIGN_SIZE[1], DESIGN_SIZE[0], 3) and img.dtype == np.uint8


def test_the_120_confusion_degrees_are_distinct_and_change_smoothly(small: FaceLibrary) -> None:
    frames = [small.confusion(d) for d in range(CONFUSION_DEGREES)]
    assert len({f.tobytes() for f in frames}) == CONFUSION_DEGREES
    steps = [distance(frames[d], frames[d + 1]) for d in range(CONFUSION_DEGREES - 1)]
    span = distance(frames[0], frames[-1])
    assert min(steps) > 0 and max(steps) < span / 10
    # Further degrees look further from the calm face.
    from_calm = [distance(frames[0], frames[d]) for d in (10, 40, 80, 119)]
    assert from_calm == sorted(from_calm)


def test_emotions_differ_and_degree_zero_is_calm(small: FaceLibrary) -> None:
    neutral, pleased = small.frame(Face("neutral")), small.frame(Face("pleased"))
    assert np.array_equal(small.confusion(0), neutral)
    assert distance(neutral, pleased) > 1.0


def test_frames_are_drawn_once_and_kept(small: FaceLibrary) -> None:
    a = small.confusion(33)
    assert small.confusion(33) is a and not a.flags.writeable


@pytest.mark.parametrize("emotion, degree, field", [("confusion", 120, "degree"), ("pleased", 3, "degree"),
                                                   ("angry", 0, "emotion")])
def test_unknown_faces_are_refused(emotion: str, degree: int, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        Face(emotion, degree)


def test_a_transition_goes_from_one_emotion_to_the_other(small: FaceLibrary) -> None:
    start, end = Face("confusion", 119), Face("pleased")
    frames = small.transition(start, end)
    assert len(frames) == TRANSITION_STEPS and frames[-1] is small.frame(end)
    to_end = [distance(f, small.frame(end)) for f in frames]
    assert to_end == sorted(to_end, reverse=True) and to_end[0] > 0


def test_the_player_plays_a_transition_then_holds(small: FaceLibrary) -> None:
    player = FacePlayer(small, transition_s=0.4)
    player.show(Face("confusion", 90), now=10.0)
    first, animating = player.frame(10.0)
    assert animating and first is not small.confusion(90)
    last, animating = player.frame(10.5)
    assert not animating and last is small.confusion(90)
    player.show(Face("confusion", 40), now=11.0)  # a new degree shows at once
    now, animating = player.frame(11.0)
    assert not animating and now is small.confusion(40)


def test_contact_sheet_and_cli(tmp_path: Path) -> None:
    sheet = contact_sheet((0, 119), extra=(), tile=(200, 120))
    assert sheet.shape[1] == 3 * 200
    out = tmp_path / "sheet.png"
    assert placemate(["faces", "--sheet", str(out)]) == 0
    img = cv2.imread(str(out))
    assert img is not None and img.shape[0] > 300 and img.shape[1] >= 1024


def test_cli_refuses_bad_degrees(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        placemate(["faces", "--sheet", str(tmp_path / "s.png"), "--degrees", "0,200"])
    assert "--degrees" in capsys.readouterr().err
    assert not (tmp_path / "s.png").exists()
