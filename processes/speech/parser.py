"""The language parser: one utterance's text -> an `Expression` (DESIGN §3, §4; thesis §III-D).

Pure: no bus, no I/O. Two passes. The first turns words into a short list of items
(an affirmation, a negation, a direction, an object, a conjunction, an unknown word);
the second joins directions to the objects they refer to. A direction with no object
refers to the held object's current position (`ref = "robot"`, the attentive model).
Directions are the person's, who faces the robot across the table: left = -y,
right = +y, front ("closer to me") = +x, behind ("further", "toward you") = -x.

"right" means a direction or "correct" by context: "to the right", "right of the
spoon", "more right" and a bare "right" are directions; "right there", "that's right",
"yes right", "all right" are affirmations; "right next to the cup" only intensifies.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

from placemate.runtime.messages import ROBOT_REF, Expression, Ref

MAX_REFS = 16
# Unknown words allowed between a direction and its object ("left of the big red spoon").
MAX_GAP = 3

# Item kinds of the first pass.
AFFIRM = "affirm"  # value: "yes" | "no"
NOT = "not"
DIR = "dir"  # value: a direction; object optional (none -> robot)
DIR_OBJ = "dir_obj"  # value: a direction; needs an object, dropped without one
DIR_ROBOT = "dir_robot"  # value: a direction; complete, relative to the held object
CLOSER = "closer"  # near the object that follows, else front (closer to the person)
FURTHER = "further"  # behind, unless it only intensifies the next direction
OBJ = "obj"  # value: a canonical object name (or "robot")
AND = "and"
BREAK = "break"  # a clause boundary: punctuation
OTHER = "other"  # a word the parser does not know

# Phrases, matched longest first. Words are after contraction expansion ("that's" ->
# "that is", "isn't" -> "is not").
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

def _words(text: str) -> frozenset[str]:
    return frozenset(text.split())


# Words that carry no meaning of their own here; skipped without breaking a phrase.
FILLERS = _words(
    "a an the of to from it is this that its my your side edge part bit little more much "
    "slightly just please put place move go set down over towards toward some lot tiny "
    "very um uh er oh okay ok so now maybe i think try"
)

# Words that make the next direction a correction of the held object's position.
MODIFIERS = _words("little bit more slightly tiny")

# What "right" means depends on its neighbours (see the module docstring).
RIGHT_DIR_BEFORE = _words(
    "the to more bit little slightly further farther go move towards toward and then very"
)
RIGHT_DIR_AFTER = frozenset(["of", "side", "hand"])
RIGHT_AFFIRM_AFTER = frozenset(["there", "here", "now"])
RIGHT_AFFIRM_BEFORE = _words(
    "is are all exactly quite yes yeah yep yup correct perfect good great"
)
RIGHT_INTENSIFIES = _words(
    "next in on by beside near behind at over above below under against onto alongside"
)

# The words the parser knows: for the recogniser's vocabulary.
VOCABULARY: frozenset[str] = frozenset(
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


@dataclass(frozen=True)
class _Item:
    kind: str
    value: str
    modified: bool = False  # after "a little", "more", ...: attentive unless an object follows


def _object_phrases(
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


def _right(words: Sequence[str], i: int) -> _Item | None:
    """What "right" at index i means, from its neighbours; None when it only intensifies."""
    # The word before looks past a comma ("yes, right" agrees); the word after does not,
    # since a comma ends the clause "right" belongs to ("that's right, in front of the cup").
    earlier = [w for w in words[:i] if w != ","]
    before = earlier[-1] if earlier else ""
    after = words[i + 1] if i + 1 < len(words) and words[i + 1] != "," else ""
    if after in RIGHT_DIR_AFTER:
        return _Item(DIR, "right")
    if after in RIGHT_INTENSIFIES and before not in ("the", "to"):
        return None
    if before in RIGHT_DIR_BEFORE:
        return _Item(DIR, "right")
    if after in RIGHT_AFFIRM_AFTER or before in RIGHT_AFFIRM_BEFORE or before == "not":
        return _Item(AFFIRM, "yes")
    return _Item(DIR, "right")


def _items(words: Sequence[str], objects: Mapping[tuple[str, ...], str]) -> list[_Item]:
    longest = max((len(p) for p in (*PHRASES, *objects)), default=1)
    items: list[_Item] = []
    modified = False
    i = 0
    while i < len(words):
        w = words[i]
        item: _Item | None = None
        n = 1
        if w == ",":
            item = _Item(BREAK, "")
        else:
            for n in range(min(longest, len(words) - i), 0, -1):
                span = tuple(words[i : i + n])
                # Object names win over phrases of the same length: a scene may hold a "left glove".
                if span in objects:
                    item = _Item(OBJ, objects[span])
                elif span in PHRASES:
                    kind, value = PHRASES[span]
                    item = _Item(kind, value, modified and kind == DIR)
                elif span == ("right",):
                    item = _right(words, i)
                    if item is not None:
                        item = _Item(item.kind, item.value, modified and item.kind == DIR)
                else:
                    continue
                break
            else:
                n = 1
                if w in MODIFIERS:
                    modified = True
                elif w not in FILLERS:
                    item = _Item(OTHER, w)
        if item is not None:
            items.append(item)
            modified = False
        i += n
    return items


def _is_direction(item: _Item) -> bool:
    return item.kind in (DIR, DIR_OBJ, DIR_ROBOT, CLOSER, FURTHER)


def _object_after(items: Sequence[_Item], j: int) -> tuple[str | None, int]:
    """The object that directly follows index j (allowing a few unknown words), its index."""
    gap = 0
    for k in range(j + 1, len(items)):
        it = items[k]
        if it.kind == OBJ:
            return it.value, k
        if it.kind == OTHER and gap < MAX_GAP:
            gap += 1
            continue
        return None, -1
    return None, -1


def _shared_object(items: Sequence[_Item], j: int) -> str | None:
    """For "left and in front of the spoon": the object of the direction after "and"."""
    k = j + 1
    while k < len(items) and items[k].kind == OTHER:
        k += 1
    if k + 1 < len(items) and items[k].kind == AND and _is_direction(items[k + 1]):
        nxt = items[k + 1]
        obj, _ = _object_after(items, k + 1)
        if obj is not None and nxt.kind in (DIR, DIR_OBJ, CLOSER):
            return obj
        if obj is None and nxt.kind in (DIR, DIR_OBJ, CLOSER):
            return _shared_object(items, k + 1)
    return None


def _ref_of(items: Sequence[_Item], j: int) -> list[Ref]:
    """The references the direction at index j makes (none, one, or several objects)."""
    it = items[j]
    if it.kind == DIR_ROBOT:
        return [Ref(it.value, ROBOT_REF)]
    obj, k = _object_after(items, j)
    nxt = items[j + 1] if j + 1 < len(items) else None
    if it.kind == FURTHER:
        if nxt is not None and _is_direction(nxt):
            return []  # "further to the left": an intensifier
        # "further from the cup" names no direction of the six
        return [] if obj is not None else [Ref("behind", ROBOT_REF)]
    if obj is None and not it.modified and it.kind != CLOSER:  # "closer" alone means to me
        obj = _shared_object(items, j)
    if it.kind == CLOSER:
        return [Ref("near", obj)] if obj is not None else [Ref("front", ROBOT_REF)]
    if obj is None:
        return [Ref(it.value, ROBOT_REF)] if it.kind == DIR else []
    refs = [Ref(it.value, obj)]
    # "left of the spoon and the fork": the same direction of every listed object
    while k + 2 < len(items) and items[k + 1].kind == AND and items[k + 2].kind == OBJ:
        k += 2
        refs.append(Ref(it.value, items[k].value))
    return refs


def parse(
    text: str, objects: Iterable[str], synonyms: Mapping[str, str] | None = None
) -> Expression:
    """Parse one utterance. `objects` are the scene's object names; `synonyms` maps other
    spoken names to them (e.g. {"mug": "cup"}; a synonym may map to "robot" for the held
    object). Unknown words are ignored; nothing known gives affirm None and no refs."""
    items = _items(tokens(text), _object_phrases(objects, synonyms))
    affirm: bool | None = None
    refs: list[Ref] = []
    negate_next = False
    for j, it in enumerate(items):
        if it.kind == NOT:
            negate_next = True
            continue
        if it.kind == AFFIRM:
            yes = it.value == "yes"
            affirm = (not yes) if negate_next else yes
            negate_next = False
        elif _is_direction(it):
            found = _ref_of(items, j)
            if not negate_next:  # "not to the left of the spoon" says where it is not: dropped
                refs.extend(r for r in found if r not in refs)
            negate_next = negate_next and not found
        elif it.kind in (BREAK, AND):
            negate_next = False
    return Expression(text=text, affirm=affirm, refs=tuple(refs[:MAX_REFS]))


def words_of(objects: Iterable[str], synonyms: Mapping[str, str] | None = None) -> set[str]:
    """Every word the parser can use for this scene: the recogniser's vocabulary."""
    out = set(VOCABULARY)
    for phrase in _object_phrases(objects, synonyms):
        out.update(phrase)
    return out
