"""`placemate eval --session N`: consecutive trials with one person, the planner's profile of
them kept between trials, rows per trial index; the person presets."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from placemate.app.eval_cli import cli
from placemate.app.evaluation import EvalSettings, Evaluator, format_table
from placemate.drivers.sim.person import PERSON_PRESETS, PersonParams
from placemate.processes.planner.profile import PersonProfile

pytestmark = pytest.mark.timeout(120)

FAR = PersonParams.from_overrides("far")


def test_a_sessions_first_trial_is_the_trial_without_sessions() -> None:
    single = Evaluator(EvalSettings(configs=("GY",), tasks=("simple",), trials=3, person=FAR))
    session = Evaluator(EvalSettings(configs=("GY",), tasks=("simple",), trials=3, person=FAR,
                                     session=3))
    for trial in range(3):
        results = session.run_session("GY", "simple", trial)
        assert [r.index for r in results] == [0, 1, 2]
        assert results[0] == single.run_trial("GY", "simple", trial)
        # Later trials have goals of their own.
        assert len({r.goal_xy for r in results}) == 3


def test_rows_per_trial_index_and_the_profile_learned_between_them() -> None:
    s = EvalSettings(configs=("GYR",), tasks=("simple",), trials=4, person=FAR, session=3,
                     goal_jitter=1.0)
    rows, results = Evaluator(s).run()
    assert [r.index for r in rows] == [0, 1, 2]
    assert all(r.trials == 4 for r in rows) and len(results) == 12
    table = format_table(rows)
    assert "trial" in table.splitlines()[0]
    # The person's offset is learned after each trial: profiles at the end of a session are
    # far from the neutral prior (on average: one session's goals may tell little).
    e = Evaluator(s)
    offsets = []
    for trial in range(6):
        profile = PersonProfile.neutral("x")
        for index in range(3):
            _, profile = e.session_trial("GYR", "simple", trial, index, profile)
        assert profile.trials == 3
        offsets.append(profile.offset())
    ox = sum(o[0] for o in offsets) / len(offsets)
    oy = sum(o[1] for o in offsets) / len(offsets)
    assert ox > 0.02 and oy < -0.01  # toward the person's +10 cm in x and -8 cm in y


def test_without_adaptation_the_planner_keeps_its_fixed_model() -> None:
    s = EvalSettings(configs=("GY",), tasks=("simple",), trials=1, person=FAR, session=2,
                     adapt=False)
    e = Evaluator(s)
    results = e.run_session("GY", "simple", 0)
    assert len(results) == 2


def test_cli_session_json_and_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "s.json"
    assert cli(["--configs", "GY", "--tasks", "simple", "--trials", "2", "--goals", "all",
                "--session", "2", "--person", "far", "--quiet", "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["session"] == 2 and doc["adapt"] is True
    assert [r["session_trial"] for r in doc["results"]] == [1, 2]
    assert all(t["session_trial"] == r["session_trial"]
               for r in doc["results"] for t in r["per_trial"])
    for bad, field in ((["--session", "0"], "session"), (["--no-adapt", "--runtime"], "adapt")):
        assert cli(["--goals", "all", "--quiet", *bad]) == 2
        assert field in capsys.readouterr().err


@pytest.mark.parametrize("name", ["offset", "unreliable", "far"])
def test_the_harder_presets_stay_within_the_documented_ranges(name: str) -> None:
    p = PersonParams.from_overrides(name)
    assert set(PERSON_PRESETS[name]) <= set(PersonParams.field_names())
    assert abs(p.point_bias_x) <= 0.10 and abs(p.point_bias_y) <= 0.10
    assert p.point_sigma <= 0.2 and p.p_outlier <= 0.2
    assert p.p_misheard <= 0.15 and p.p_wrong_ref <= 0.15 and p.p_answer >= 0.7
