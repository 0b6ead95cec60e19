"""The language parser: a table of sentences with their expected expressions, and the
phrasebooks' sentences (the speech tests' and the simulated person's) parsing back to what
they were built from."""

from __future__ import annotations

import random

import pytest

from placemate.processes.speech.parser import parse
from placemate.runtime.messages import DIRECTIONS, ROBOT_REF, Expression, Ref
from placemate.runtime.vocabulary import PLAIN, SPOKEN, Phrasebook, sentence, spoken_name, tokens, words_of

OBJECTS = ("bowl", "fork", "spoon", "cup")
SYNONYMS = {"mug": "cup", "dish": "bowl", "box": ROBOT_REF}
R = ROBOT_REF

# (sentence, affirm, refs as (dir, ref) pairs)
TABLE: list[tuple[str, bool | None, list[tuple[str, str]]]] = [
    # affirmation
    ("yes", True, []),
    ("Yeah.", True, []),
    ("yep", True, []),
    ("correct", True, []),
    ("that's it", True, []),
    ("That is it!", True, []),
    ("right there", True, []),
    ("perfect, exactly", True, []),
    ("yes, put it there", True, []),
    # negation
    ("no", False, []),
    ("nope", False, []),
    ("not there", False, []),
    ("wrong", False, []),
    ("the other way", False, []),
    ("no, that's not it", False, []),
    ("not quite", False, []),
    ("that isn't right", False, []),
    ("not correct", False, []),
    # every direction relative to an object
    ("to the left of the spoon", None, [("left", "spoon")]),
    ("left of the bowl", None, [("left", "bowl")]),
    ("to the right of the fork", None, [("right", "fork")]),
    ("on the right side of the cup", None, [("right", "cup")]),
    ("in front of the fork", None, [("front", "fork")]),
    ("behind the bowl", None, [("behind", "bowl")]),
    ("in back of the spoon", None, [("behind", "spoon")]),
    ("on the cup", None, [("on", "cup")]),
    ("on top of the bowl", None, [("on", "bowl")]),
    ("near the spoon", None, [("near", "spoon")]),
    ("next to the fork", None, [("near", "fork")]),
    ("beside the cup", None, [("near", "cup")]),
    ("close to the bowl", None, [("near", "bowl")]),
    ("by the spoon", None, [("near", "spoon")]),
    ("closer to the fork", None, [("near", "fork")]),
    # synonyms, plurals, unknown adjectives in between
    ("to the left of the mug", None, [("left", "cup")]),
    ("in front of the dish", None, [("front", "bowl")]),
    ("left of the big shiny spoon", None, [("left", "spoon")]),
    ("near the cups", None, [("near", "cup")]),
    ("left of the box", None, [("left", R)]),
    # conjunctions
    ("to the left of the spoon, but in front of the fork", None,
     [("left", "spoon"), ("front", "fork")]),
    ("left of the spoon and in front of the fork", None, [("left", "spoon"), ("front", "fork")]),
    ("behind the cup and right of the bowl", None, [("behind", "cup"), ("right", "bowl")]),
    ("left and in front of the spoon", None, [("left", "spoon"), ("front", "spoon")]),
    ("left of the spoon and the fork", None, [("left", "spoon"), ("left", "fork")]),
    ("near the cup and behind the spoon then left of the bowl", None,
     [("near", "cup"), ("behind", "spoon"), ("left", "bowl")]),
    # attentive corrections relative to the held object
    ("a little to the left", None, [("left", R)]),
    ("more to the right", None, [("right", R)]),
    ("closer to me", None, [("front", R)]),
    ("a little closer", None, [("front", R)]),
    ("toward me", None, [("front", R)]),
    ("further", None, [("behind", R)]),
    ("further from me", None, [("behind", R)]),
    ("a bit further away", None, [("behind", R)]),
    ("toward you", None, [("behind", R)]),
    ("further to the left", None, [("left", R)]),
    ("to the left and closer to me", None, [("left", R), ("front", R)]),
    ("to your left", None, [("right", R)]),
    ("near there", None, [("near", R)]),
    # answers with corrections
    ("no, a little to the left", False, [("left", R)]),
    ("no, more to the right", False, [("right", R)]),
    ("yes, but a bit closer to me", True, [("front", R)]),
    ("nope, behind the spoon", False, [("behind", "spoon")]),
    ("no, not to the left, to the right", False, [("right", R)]),
    ("not on the cup but next to it", None, []),
    # the "right" ambiguity
    ("right", None, [("right", R)]),
    ("that's right", True, []),
    ("that is right", True, []),
    ("yes, right", True, []),
    ("alright", True, []),
    ("no, right", False, [("right", R)]),
    ("not right", False, []),
    ("right of the spoon", None, [("right", "spoon")]),
    ("to the right there", None, [("right", R)]),
    ("right next to the cup", None, [("near", "cup")]),
    ("right in front of the fork", None, [("front", "fork")]),
    ("right on the bowl", None, [("right", "bowl")]),  # "of" written as "on"
    # "of" written as "on" by an open-vocabulary recogniser
    ("left on the bowl", None, [("left", "bowl")]),
    ("to the right on the cup", None, [("right", "cup")]),
    ("in front on the fork", None, [("front", "fork")]),
    ("left, on the cup", None, [("left", R), ("on", "cup")]),
    ("in back on the cup", None, [("behind", "cup")]),
    # "of" written as "and", and near-words for the scene's objects ("curb" for the cup)
    ("on the left and the fork", None, [("left", "fork")]),
    ("on top and the fork", None, [("on", "fork")]),
    ("to the left of the spoon and the fork", None, [("left", "spoon"), ("left", "fork")]),
    ("on the left on the curb", None, [("left", "cup")]),
    ("next to the ball", None, [("near", "bowl")]),
    # numbers and "stop" say nothing about placing
    ("three three four six nine two", None, []),
    ("stop", None, []),
    ("yes right there", True, []),
    ("more right", None, [("right", R)]),
    # unrelated sentences
    ("feels like these days go on forever", None, []),
    ("what time is it", None, []),
    ("", None, []),
    ("the spoon", None, []),
    ("I like the fork", None, []),
    ("hmm let me think", None, []),
    ("go on", None, []),
    ("12345 !!!", None, []),
]


def test_table_is_large_and_covers_every_direction() -> None:
    assert len(TABLE) >= 60
    covered = {d for _, _, refs in TABLE for d, _ in refs}
    assert covered == set(DIRECTIONS)


@pytest.mark.timeout(10)
@pytest.mark.parametrize(("text", "affirm", "refs"), TABLE)
def test_parse_table(text: str, affirm: bool | None, refs: list[tuple[str, str]]) -> None:
    got = parse(text, OBJECTS, SYNONYMS)
    assert got == Expression(text=text, affirm=affirm, refs=tuple(Ref(d, r) for d, r in refs))


def test_unknown_objects_are_not_references() -> None:
    # "plate" is not in the scene: a direction with no known object is attentive
    assert parse("left of the plate", OBJECTS).refs == (Ref("left", R),)
    # with "plate" in the scene it is the reference
    assert parse("left of the plate", (*OBJECTS, "plate")).refs == (Ref("left", "plate"),)


def test_multi_word_object_names() -> None:
    objects = ("salt_shaker", "coffee mug")
    assert parse("behind the salt shaker", objects).refs == (Ref("behind", "salt_shaker"),)
    assert parse("near the coffee mug", objects).refs == (Ref("near", "coffee mug"),)


def test_tokens_expand_contractions() -> None:
    assert tokens("That's right, isn't it?") == ["that", "is", "right", ",", "is", "not", "it", ","]


def test_words_of_includes_scene_objects() -> None:
    words = words_of(OBJECTS, {"mug": "cup"})
    assert {"left", "right", "yes", "no", "spoon", "mug", "further"} <= words


@pytest.mark.timeout(30)
def test_generated_sentences_parse_back() -> None:
    rng = random.Random(7)
    refs_pool = [Ref(d, R) for d in SPOKEN.robot] + [
        Ref(d, o) for d in SPOKEN.objects for o in OBJECTS
    ]
    for _ in range(3000):
        answer = rng.choice([True, False, None])
        refs = tuple(dict.fromkeys(rng.sample(refs_pool, rng.choice([0, 1, 1, 2, 3]))))
        text = sentence(answer, refs, SPOKEN, rng)
        if text is None:
            assert answer is None and not refs
            continue
        # as typed, and as a recogniser hears it: no punctuation
        for variant in (text, text.replace(",", "")):
            got = parse(variant, OBJECTS)
            assert (got.affirm, set(got.refs)) == (answer, set(refs)), variant


@pytest.mark.parametrize("book", [SPOKEN, PLAIN], ids=["spoken", "plain"])
def test_every_wording_of_a_phrasebook_parses_alone(book: Phrasebook) -> None:
    for words in book.yes + book.yes_before_refs:
        assert parse(words, OBJECTS).affirm is True, words
    for words in book.no:
        assert parse(words, OBJECTS).affirm is False, words
    for d, wordings in book.robot.items():
        for words in wordings:
            assert parse(words, OBJECTS).refs == (Ref(d, R),), words
    for d, templates in book.objects.items():
        for template in templates:
            words = template.format(spoken_name("salt_shaker"))
            assert parse(words, ("salt_shaker",)).refs == (Ref(d, "salt_shaker"),), words


def test_without_a_random_generator_a_sentence_takes_the_first_wordings() -> None:
    refs = (Ref("left", "spoon"), Ref("near", "cup"), Ref("front", R))
    assert sentence(True, refs, SPOKEN) == "yes, to the left of the spoon and near the cup and closer to me"
    assert sentence(False, refs[2:], PLAIN) == "no, a little closer to me"
    assert sentence(None, (), PLAIN) is None


def test_the_simulated_persons_sentences_parse_to_what_it_meant() -> None:
    """Every sentence the simulated person can say (the `PLAIN` phrasebook), typed or heard
    without punctuation, parses to the person's answer and references."""
    import itertools

    refs_pool = [Ref(d, R) for d in ("left", "right", "front", "behind")] + [
        Ref(d, o) for d in DIRECTIONS for o in OBJECTS
    ]
    checked = 0
    for answer in (True, False, None):
        for k in (0, 1, 2):
            for refs in itertools.permutations(refs_pool, k):
                text = sentence(answer, refs, PLAIN)
                if text is None:
                    continue
                for variant in (text, text.replace(",", "")):
                    got = parse(variant, OBJECTS)
                    assert (got.affirm, set(got.refs)) == (answer, set(refs)), variant
                    checked += 1
    assert checked > 1000


def test_near_words_stand_for_an_object_only_when_the_scene_has_it() -> None:
    assert parse("left of the ball", ["bowl", "cup"]).refs == (Ref("left", "bowl"),)
    assert parse("left of the ball", ["cup"]).refs == (Ref("left", ROBOT_REF),)
    # a scene object of that name wins over the near-word
    assert parse("left of the ball", ["bowl", "ball"]).refs == (Ref("left", "ball"),)


def test_words_whisper_writes_for_a_no_are_a_no() -> None:
    assert parse("run, more to the right", OBJECTS) == Expression(
        "run, more to the right", False, (Ref("right", ROBOT_REF),))
    assert parse("note", OBJECTS).affirm is False
