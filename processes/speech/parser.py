"""The language parser: one utterance's text -> an `Expression` (thesis §III-D).

Pure: no bus, no I/O. The words and what they mean are the shared vocabulary
(`placemate.runtime.vocabulary`); the parser decides how they combine. Two passes. The
first turns words into a short list of items (an affirmation, a negation, a direction, an
object, a conjunction, an unknown word); the second joins directions to the objects they
refer to. A direction with no object refers to the held object's current position
(`ref = "robot"`, the attentive model).

"left on the X", "right on the X" and "in front on the X" mean "of the X": recognisers
that write what they hear often write "of" as "on" (measured: most of Whisper's misses on
"right of the X"), which outweighs "right on the X" meaning "exactly on it"; say "on top
of the X" for that. For the same reason "and" between a direction and an object is "of"
("left and the cup", "on top and the cup"), and a few words Whisper writes for an object's
name stand for it when the scene has that object (`HEARD_AS`: "curb" for the cup), and
two for a "no" ("run" for "wrong", "note" for "nope"; none for a "yes").

"right" means a direction or "correct" by context: "to the right", "right of the
spoon", "more right" and a bare "right" are directions; "right there", "that's right",
"yes right", "all right" are affirmations; "right next to the cup" only intensifies.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

from placemate.runtime.messages import ROBOT_REF, Expression, Ref
from placemate.runtime.vocabulary import (
    AFFIRM,
    AND,
    CLOSER,
    DIR,
    DIR_OBJ,
    DIR_ROBOT,
    FILLERS,
    FURTHER,
    HEARD_AS,
    NO_HEARD_AS,
    NOT,
    OBJ,
    PHRASES,
    object_phrases,
    tokens,
    word_set,
)

MAX_REFS = 16
# Unknown words allowed between a direction and its object ("left of the big red spoon").
MAX_GAP = 3

# Item kinds of the first pass besides the vocabulary's meanings.
BREAK = "break"  # a clause boundary: punctuation
OTHER = "other"  # a word the parser does not know

# Words that make the next direction a correction of the held object's position.
MODIFIERS = word_set("little bit more slightly tiny")

# What "right" means depends on its neighbours (see the module docstring).
RIGHT_DIR_BEFORE = word_set(
    "the to more bit little slightly further farther go move towards toward and then very"
)
RIGHT_DIR_AFTER = frozenset(["of", "side", "hand"])
RIGHT_AFFIRM_AFTER = frozenset(["there", "here", "now"])
RIGHT_AFFIRM_BEFORE = word_set(
    "is are all exactly quite yes yeah yep yup correct perfect good great"
)
RIGHT_INTENSIFIES = word_set(
    "next in by beside near behind at over above below under against onto alongside"
)


@dataclass(frozen=True)
class _Item:
    kind: str
    value: str
    modified: bool = False  # after "a little", "more", ...: attentive unless an object follows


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


def _names(objects: Iterable[str], synonyms: Mapping[str, str] | None) -> dict[tuple[str, ...], str]:
    """The scene's object phrases, and the words a recogniser writes for them ("curb")."""
    names = object_phrases(objects, synonyms)
    for words, canonical in list(names.items()):
        for near in HEARD_AS.get(" ".join(words), ()):
            names.setdefault((near,), canonical)
    return names


def _on_as_of(items: list[_Item]) -> list[_Item]:
    """Drop the "on" of "left on the cup", "right on the cup", "in front on the cup", and the
    "and" of "left and the cup", "on top and the cup" (see the module docstring)."""
    out = []
    for j, it in enumerate(items):
        if it in (_Item(DIR_OBJ, "on"), _Item(AND, "")) and 0 < j < len(items) - 1 \
                and items[j + 1].kind == OBJ:
            k = j - 1
            while k > 0 and items[k] == _Item(OTHER, "top"):
                k -= 1
            before = items[k]
            if (before.kind == DIR and before.value in ("left", "right", "front")
                    or it.kind == AND and _is_direction(before)):
                continue
        out.append(it)
    return out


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
    words = ["no" if w in NO_HEARD_AS else w for w in tokens(text)]
    items = _on_as_of(_items(words, _names(objects, synonyms)))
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

