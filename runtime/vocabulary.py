"""The words of placing: what the parser understands, what the recogniser listens for, and
what a person (simulated or synthesised) says.

Directions are the person's, who faces the robot across the table: left = -y, right = +y,
front ("closer to me") = +x, behind ("further", "toward you") = -x; a direction with no
object refers to the held object's current position (`ROBOT_REF`).

Two halves, one vocabulary:
- understanding: `tokens` splits text into words, `PHRASES` gives the phrases their
  meaning, `FILLERS` are skipped, `object_phrases` names the scene's objects, and
  `words_of` is every word of a scene (the recogniser's vocabulary);
- speaking: a `Phrasebook` holds the wordings of answers and relations, and `sentence`
  builds one utterance from them. `SPOKEN` has several wordings of each (the speech
  tests and the recogniser's language model draw among them); `PLAIN` has one, the
  simulated person's.
Every wording of a phrasebook parses back to what it says (tested).
"""

from __future__ import annotations

import random
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

from placemate.runtime.messages import ROBOT_REF, Ref

# --- understanding ---

# What a word or phrase means (the parser's first pass turns them into items of these kinds).
AFFIRM = "affirm"  # value: "yes" | "no"
NOT = "not"
DIR = "dir"  # value: a direction; object optional (none -> robot)
DIR_OBJ = "dir_obj"  # value: a direction; needs an object, dropped without one
DIR_ROBOT = "dir_robot"  # value: a direction; complete, relative to the held object
CLOSER = "closer"  # near the object that follows, else front (closer to the person)
FURTHER = "further"  # behind, unless it only intensifies the next direction
OBJ = "obj"  # value: a canonical object name (or "robot")
AND = "and"

# Phrases, matched longest first. Words are after contraction expansion ("that's" ->
# "that is", "isn't" -> "is not"). "right" is not here: it means a direction or "correct"
# by context, which the parser decides.
PHRASES: dict[tuple[str, ...], tuple[str, str]] = {
    # affirmation
    ("yes",): (AFFIRM, "yes"),
    ("yeah",): (AFFIRM, "yes"),
    ("yep",): (AFFIRM, "yes"),
    ("yup",): (AFFIRM, "yes"),
    ("correct",): (AFFIRM, "yes"),
    ("exactly",): (AFFIRM, "yes"),
    ("perfect",): (AFFIRM, "yes"),
    ("good",): (AFFIRM, "yes"),
    ("great",): (AFFIRM, "yes"),
    ("affirmative",): (AFFIRM, "yes"),
    ("that", "is", "it"): (AFFIRM, "yes"),
    ("this", "is", "it"): (AFFIRM, "yes"),
    ("there", "you", "go"): (AFFIRM, "yes"),
    ("spot", "on"): (AFFIRM, "yes"),
    # negation
    ("no",): (AFFIRM, "no"),
    ("nope",): (AFFIRM, "no"),
    ("nah",): (AFFIRM, "no"),
    ("wrong",): (AFFIRM, "no"),
    ("incorrect",): (AFFIRM, "no"),
    ("negative",): (AFFIRM, "no"),
    ("not", "there"): (AFFIRM, "no"),
    ("not", "here"): (AFFIRM, "no"),
    ("not", "quite"): (AFFIRM, "no"),
    ("not", "that"): (AFFIRM, "no"),
    ("not", "it"): (AFFIRM, "no"),
    ("the", "other", "way"): (AFFIRM, "no"),
    ("other", "way"): (AFFIRM, "no"),
    ("not",): (NOT, ""),
    # left / right, also as the robot sees them ("your left" is the person's right)
    ("left",): (DIR, "left"),
    ("leftward",): (DIR, "left"),
    ("leftwards",): (DIR, "left"),
    ("my", "left"): (DIR, "left"),
    ("my", "right"): (DIR, "right"),
    ("your", "left"): (DIR, "right"),
    ("your", "right"): (DIR, "left"),
    ("rightward",): (DIR, "right"),
    ("rightwards",): (DIR, "right"),
    # front: toward the person
    ("in", "front"): (DIR, "front"),
    ("front",): (DIR, "front"),
    ("closer", "to", "me"): (DIR_ROBOT, "front"),
    ("nearer", "to", "me"): (DIR_ROBOT, "front"),
    ("toward", "me"): (DIR_ROBOT, "front"),
    ("towards", "me"): (DIR_ROBOT, "front"),
    ("my", "way"): (DIR_ROBOT, "front"),
    ("closer",): (CLOSER, ""),
    ("nearer",): (CLOSER, ""),
    # behind: away from the person, toward the robot
    ("behind",): (DIR, "behind"),
    ("in", "back", "of"): (DIR, "behind"),
    ("in", "back", "on"): (DIR, "behind"),  # Whisper writes "of" as "on" (docs/speech.md)
    ("further", "from", "me"): (DIR_ROBOT, "behind"),
    ("farther", "from", "me"): (DIR_ROBOT, "behind"),
    ("away", "from", "me"): (DIR_ROBOT, "behind"),
    ("further", "away"): (DIR_ROBOT, "behind"),
    ("farther", "away"): (DIR_ROBOT, "behind"),
    ("toward", "you"): (DIR_ROBOT, "behind"),
    ("towards", "you"): (DIR_ROBOT, "behind"),
    ("closer", "to", "you"): (DIR_ROBOT, "behind"),
    ("nearer", "to", "you"): (DIR_ROBOT, "behind"),
    ("further",): (FURTHER, ""),
    ("farther",): (FURTHER, ""),
    ("back",): (FURTHER, ""),
    # on
    ("on", "top", "of"): (DIR_OBJ, "on"),
    ("on",): (DIR_OBJ, "on"),
    ("onto",): (DIR_OBJ, "on"),
    ("at",): (DIR_OBJ, "on"),
    # near
    ("near",): (DIR_OBJ, "near"),
    ("nearby",): (DIR_OBJ, "near"),
    ("next", "to"): (DIR_OBJ, "near"),
    ("beside",): (DIR_OBJ, "near"),
    ("by",): (DIR_OBJ, "near"),
    ("close", "to"): (DIR_OBJ, "near"),
    ("around",): (DIR_OBJ, "near"),
    ("alongside",): (DIR_OBJ, "near"),
    # the current position as a reference ("near there")
    ("there",): (OBJ, ROBOT_REF),
    ("here",): (OBJ, ROBOT_REF),
    ("and",): (AND, ""),
    ("but",): (AND, ""),
    ("then",): (AND, ""),
}


def word_set(text: str) -> frozenset[str]:
    return frozenset(text.split())


# Words that carry no meaning of their own here; skipped without breaking a phrase.
FILLERS = word_set(
    "a an the of to from it is this that its my your side edge part bit little more much "
    "slightly just please put place move go set down over towards toward some lot tiny "
    "very um uh er oh okay ok so now maybe i think try"
)

# Every word the parser knows, before the scene's object names.
WORDS: frozenset[str] = frozenset(
    {w for phrase in PHRASES for w in phrase} | FILLERS | {"right", "all"}
)

_CONTRACTIONS = (
    (re.compile(r"\b(that|it|there|here|what|this)'s\b"), r"\1 is"),
    (re.compile(r"\b(\w+)n't\b"), r"\1 not"),
    (re.compile(r"\bcan not\b"), "cannot"),
    (re.compile(r"\b(you|we|they)'re\b"), r"\1 are"),
    (re.compile(r"\b(i)'m\b"), r"\1 am"),
    (re.compile(r"\balright\b"), "all right"),
)
_TOKEN = re.compile(r"[a-z]+|[,.;:!?]")


def tokens(text: str) -> list[str]:
    """Lower-case words, contractions expanded, clause punctuation kept as ","."""
    t = text.lower().replace("\u2019", "'").replace("_", " ").replace("-", " ")
    for pattern, repl in _CONTRACTIONS:
        t = pattern.sub(repl, t)
    t = t.replace("'", "")
    return ["," if tok in ",.;:!?" else tok for tok in _TOKEN.findall(t)]


def object_phrases(
    objects: Iterable[str], synonyms: Mapping[str, str] | None
) -> dict[tuple[str, ...], str]:
    """Token sequences naming each object (its name, its plural, its synonyms)."""
    names: dict[tuple[str, ...], str] = {}
    pairs = [(o, o) for o in objects] + list((synonyms or {}).items())
    for spoken, canonical in pairs:
        words = tuple(w for w in tokens(spoken) if w != ",")
        if not words:
            continue
        names[words] = canonical
        names[(*words[:-1], words[-1] + "s")] = canonical
        if words[-1].endswith(("s", "sh", "ch", "x")):
            names[(*words[:-1], words[-1] + "es")] = canonical
    return names


# Words an open-vocabulary recogniser (Whisper) writes for an object's name, measured on the
# synthesised tuning set; the parser reads them as the object when the scene has it.
HEARD_AS: dict[str, tuple[str, ...]] = {
    "cup": ("curb",),
    "bowl": ("ball",),
    "fork": ("fog", "board"),
}
# Words it writes for a "no" (never for a "yes": a misheard yes is the worst error).
NO_HEARD_AS = frozenset({"run", "note"})


def words_of(objects: Iterable[str], synonyms: Mapping[str, str] | None = None) -> set[str]:
    """Every word the parser can use for this scene: the recogniser's vocabulary."""
    out = set(WORDS)
    for phrase in object_phrases(objects, synonyms):
        out.update(phrase)
    return out


def spoken_name(name: str) -> str:
    """An object's name as said aloud: "salt_shaker" -> "salt shaker"."""
    return name.replace("_", " ")


# --- speaking ---


@dataclass(frozen=True)
class Phrasebook:
    """The wordings of answers and relations. `robot` maps a direction to phrases relative
    to the held object; `objects` maps it to templates relative to a scene object, `{}`
    standing for the object's name."""

    yes: tuple[str, ...]
    yes_before_refs: tuple[str, ...]  # a yes that reads right when a reference follows
    no: tuple[str, ...]
    robot: Mapping[str, tuple[str, ...]]
    objects: Mapping[str, tuple[str, ...]]
    joiners: tuple[str, ...]  # between two references

    def texts(self) -> list[str]:
        """Every wording, object templates with an empty name."""
        return [*self.yes, *self.no, *self.joiners, *(t for ts in self.robot.values() for t in ts),
                *(t.format("") for ts in self.objects.values() for t in ts)]


def _pick(options: Sequence[str], rng: random.Random | None) -> str:
    """One wording: drawn with `rng`, else the first."""
    return options[0] if rng is None else rng.choice(options)


def ref_phrase(ref: Ref, book: Phrasebook, rng: random.Random | None = None) -> str:
    """The words for one relation."""
    if ref.ref == ROBOT_REF:
        return _pick(book.robot[ref.dir], rng)
    return _pick(book.objects[ref.dir], rng).format(spoken_name(ref.ref))


def sentence(answer: bool | None, refs: Sequence[Ref], book: Phrasebook,
             rng: random.Random | None = None) -> str | None:
    """One sentence saying `answer` (if not None) and every ref, e.g. "no, a little to the
    left"; None when there is nothing to say. Each wording is drawn with `rng`, or is the
    first of its kind without one (deterministic)."""
    parts: list[str] = []
    if answer is not None:
        parts.append(_pick((book.yes_before_refs if refs else book.yes) if answer else book.no, rng))
    # Object references first: "to the right and left of the spoon" would share the spoon.
    ordered = [r for r in refs if r.ref != ROBOT_REF] + [r for r in refs if r.ref == ROBOT_REF]
    spoken = [ref_phrase(r, book, rng) for r in ordered]
    if spoken:
        body = spoken[0]
        for s in spoken[1:]:
            body += _pick(book.joiners, rng) + s
        parts.append(body)
    return ", ".join(parts) if parts else None


_YES = ("yes", "yeah", "yep", "correct", "that's it", "right there", "that's right", "exactly")

SPOKEN = Phrasebook(
    yes=_YES,
    # Before a reference, "that's right in front of the cup" would read as "just in front of".
    yes_before_refs=tuple(y for y in _YES if y != "that's right"),
    no=("no", "nope", "not there", "wrong", "no, not there", "not quite", "the other way"),
    robot={
        "left": ("a little to the left", "more to the left", "to the left", "a bit more left"),
        "right": ("a little to the right", "more to the right", "to the right", "a bit more right"),
        "front": ("closer to me", "a little closer", "toward me", "more to the front"),
        "behind": ("further", "further from me", "a bit further away", "toward you"),
        "on": ("on there",),
        "near": ("near there", "close to there"),
    },
    objects={
        "left": ("to the left of the {}", "left of the {}", "on the left of the {}"),
        "right": ("to the right of the {}", "right of the {}", "on the right side of the {}"),
        "front": ("in front of the {}", "just in front of the {}"),
        "behind": ("behind the {}", "just behind the {}", "in back of the {}"),
        # not "right on the {}": a recogniser hears "right of the {}" as that too often
        "on": ("on the {}", "on top of the {}"),
        "near": ("near the {}", "next to the {}", "beside the {}", "close to the {}", "by the {}"),
    },
    joiners=(" and ", ", and ", ", but ", " and also "),
)

# The simulated person: one wording each, and a correction of the held object always said
# as a small one ("a little ...").
PLAIN = Phrasebook(
    yes=("yes",),
    yes_before_refs=("yes",),
    no=("no",),
    robot={
        "left": ("a little to the left",),
        "right": ("a little to the right",),
        "front": ("a little closer to me",),
        "behind": ("a little farther from me",),
    },
    objects={d: ts[:1] for d, ts in SPOKEN.objects.items()},
    joiners=(" and ",),
)
