"""A person's profile: its estimates, its JSON, and the store that keeps one file per person
(read back through the file, reported and replaced by the prior when unusable)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from placemate.processes.planner.profile import (
    ANSWER_ERROR_PRIOR,
    PersonProfile,
    ProfileError,
    ProfileStore,
    SaveError,
    neutral_weights,
)
from placemate.runtime.messages import MessageError, TrialControl

pytestmark = pytest.mark.timeout(30)


def learned(person: str) -> PersonProfile:
    w = np.zeros_like(neutral_weights())
    w[7] = 1.0
    return PersonProfile.neutral(person).with_trial(w, (5.0, 20.0), (2.0, 30.0), (12.0, 4.0))


def test_the_neutral_prior_is_the_models_assumptions() -> None:
    p = PersonProfile.neutral("new")
    assert p.offset() == pytest.approx((0.0, 0.0), abs=1e-12)
    assert p.spread() == 0.12
    assert p.answer_error == pytest.approx(ANSWER_ERROR_PRIOR[0] / sum(ANSWER_ERROR_PRIOR))
    assert p.ref_error == pytest.approx(0.1)
    assert p.answer_rate == pytest.approx(0.9)
    assert p.trials == 0


def test_a_trial_keeps_every_hypothesis_alive() -> None:
    p = learned("ann")
    assert p.trials == 1
    assert np.all(p.weights > 0) and p.weights.sum() == pytest.approx(1.0)
    assert p.weights[7] > 0.9


def test_a_profile_persists_through_its_file(tmp_path: Path) -> None:
    store = ProfileStore(tmp_path / "people")
    p = learned("ann")
    store.save(p)
    again = ProfileStore(tmp_path / "people")  # a restarted planner
    loaded, problem = again.load("ann")
    assert problem is None
    assert loaded.person == "ann" and loaded.trials == 1
    np.testing.assert_allclose(loaded.weights, p.weights)
    assert (loaded.answer_errors, loaded.ref_errors, loaded.answers) == (
        p.answer_errors, p.ref_errors, p.answers)
    assert [f.name for f in (tmp_path / "people").iterdir()] == [store.path("ann").name]


def test_a_new_and_the_unknown_person_get_the_neutral_prior(tmp_path: Path) -> None:
    store = ProfileStore(tmp_path)
    store.save(learned("ann"))
    for person in ("bob", ""):
        p, problem = store.load(person)
        assert problem is None and p.trials == 0 and p.person == person
        np.testing.assert_allclose(p.weights, neutral_weights())


@pytest.mark.parametrize(("text", "field"), [
    ("{not json", "Expecting property name"),
    ('{"version": 9}', "version"),
    ("[]", "expected a JSON object"),
])
def test_an_unreadable_file_is_reported_and_replaced_by_the_prior(tmp_path: Path, text: str,
                                                                  field: str) -> None:
    store = ProfileStore(tmp_path)
    store.path("ann").write_text(text)
    p, problem = store.load("ann")
    assert problem is not None and field in problem and str(store.path("ann")) in problem
    assert p.trials == 0 and p.person == "ann"
    store.save(learned("ann"))  # the next save replaces it
    assert store.load("ann")[1] is None


@pytest.mark.parametrize(("key", "value"), [
    ("weights", [1.0, 2.0]),
    ("weights", [-1.0] * len(neutral_weights())),
    ("offsets", [0.0]),
    ("spreads", [0.1, 0.2, 0.3]),
    ("answer_errors", [1.0]),
    ("ref_errors", [0.0, 0.0]),
    ("answers", "many"),
    ("trials", -1),
    ("person", 3),
])
def test_a_malformed_field_is_named(key: str, value: object) -> None:
    doc = learned("ann").to_json()
    doc[key] = value
    with pytest.raises(ProfileError, match=key):
        PersonProfile.from_json(json.loads(json.dumps(doc)))


def test_a_file_of_another_person_is_not_used(tmp_path: Path) -> None:
    store = ProfileStore(tmp_path)
    store.path("bob").write_text(json.dumps(learned("ann").to_json()))
    p, problem = store.load("bob")
    assert problem is not None and "person" in problem and p.trials == 0


def test_a_failed_save_raises_and_leaves_no_temporary_file(tmp_path: Path) -> None:
    blocker = tmp_path / "people"
    blocker.write_text("a file where the folder should be")
    with pytest.raises(SaveError, match="ann"):
        ProfileStore(blocker).save(learned("ann"))
    assert sorted(f.name for f in tmp_path.iterdir()) == ["people"]


def test_trial_control_carries_the_person_id() -> None:
    base = {"cmd": "start", "trial": 1, "config": "GY", "task": "simple"}
    assert TrialControl.from_wire(base).person == ""
    c = TrialControl.from_wire({**base, "person": "ann"})
    assert c.person == "ann" and c.to_wire()["person"] == "ann"
    with pytest.raises(MessageError, match="person"):
        TrialControl.from_wire({**base, "person": 7})
