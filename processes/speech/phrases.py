"""Sentences a person might say for an answer and some references, in the parser's words.

The inverse of the parser, for the simulated person, the synthesised-speech test and the
recogniser's language model: `parse(sentence(answer, refs, rng), objects)` gives back
`answer` and `refs` (tested). Pure; deterministic for a given `random.Random`.
"""

from __future__ import annotations

import random
from collections.abc import Sequence

from placemate.runtime.messages import ROBOT_REF, Ref

YES = ("yes", "yeah", "yep", "correct", "that's it", "right there", "that's right", "exactly")
# Before a reference, "that's right in front of the cup" would read as "just in front of".
YES_BEFORE_REFS = tuple(y for y in YES if y != "that's right")
NO = ("no", "nope", "not there", "wrong", "no, not there", "not quite", "the other way")

# Relative to the held object (the attentive model).
ROBOT_TEMPLATES: dict[str, tuple[str, ...]] = {
    "left": ("a little to the left", "more to the left", "to the left", "a bit more left"),
    "right": ("a little to the right", "more to the right", "to the right", "a bit more right"),
    "front": ("closer to me", "a little closer", "toward me", "more to the front"),
    "behind": ("further", "further from me", "a bit further away", "toward you"),
    "on": ("on there",),
    "near": ("near there", "close to there"),
}

# Relative to a scene object; {} is the object's name.
OBJECT_TEMPLATES: dict[str, tuple[str, ...]] = {
    "left": ("to the left of the {}", "left of the {}", "on the left of the {}"),
    "right": ("to the right of the {}", "right of the {}", "on the right side of the {}"),
    "front": ("in front of the {}", "just in front of the {}"),
    "behind": ("behind the {}", "just behind the {}", "in back of the {}"),
    # not "right on the {}": a recogniser hears "right of the {}" as that too often
    "on": ("on the {}", "on top of the {}"),
    "near": ("near the {}", "next to the {}", "beside the {}", "close to the {}", "by the {}"),
}

JOINERS = (" and ", ", and ", ", but ", " and also ")


def ref_phrase(ref: Ref, rng: random.Random) -> str:
    if ref.ref == ROBOT_REF:
        return rng.choice(ROBOT_TEMPLATES[ref.dir])
    return rng.choice(OBJECT_TEMPLATES[ref.dir]).format(ref.ref.replace("_", " "))


def sentence(answer: bool | None, refs: Sequence[Ref], rng: random.Random) -> str | None:
    """One sentence saying `answer` (if not None) and every ref; None when there is nothing
    to say."""
    parts: list[str] = []
    if answer is not None:
        parts.append(rng.choice((YES_BEFORE_REFS if refs else YES) if answer else NO))
    # Object references first: "to the right and left of the spoon" would share the spoon.
    ordered = [r for r in refs if r.ref != ROBOT_REF] + [r for r in refs if r.ref == ROBOT_REF]
    spoken = [ref_phrase(r, rng) for r in ordered]
    if spoken:
        body = spoken[0]
        for s in spoken[1:]:
            body += rng.choice(JOINERS) + s
        parts.append(body)
    return ", ".join(parts) if parts else None
