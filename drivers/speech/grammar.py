"""Whisper's own judgement of a placing sentence it did not write.

Whisper writes near-words for some voices ("i'm there" for "on there", "connect" for
"correct"), which the parser cannot read. pocketsphinx, hearing the same utterance with the
placing vocabulary and its language model, often gets such an utterance right. So when
Whisper's text does not consist of the parser's words alone, pocketsphinx's sentence is put
to Whisper: both texts are scored by Whisper on the same encoder output, teacher-forced
(CTranslate2's `Whisper.align` gives each token's probability), and pocketsphinx's sentence
is taken when its average token log-probability is at most `margin` below that of
Whisper's own text (`answer_margin`, narrower, when it may hold a yes or a no). Speech
outside the vocabulary is kept out twice: pocketsphinx must accept it (its free-phone
margin) and Whisper must find the sentence nearly as likely as the words it wrote
(measured on the tuning parts: docs/speech.md).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from placemate.drivers.speech.transcriber import may_hold_answer
from placemate.runtime.vocabulary import (
    AFFIRM,
    HEARD_AS,
    NO_HEARD_AS,
    PHRASES,
    SPOKEN,
    tokens,
    words_of,
)

Encoded = tuple[np.ndarray, int]  # Whisper's encoder output (1, frames / 2, width) and its frames

# The answer wordings: a comma goes after one that opens a sentence, as Whisper writes it
# ("No, to the left"), so that punctuation does not weigh in the comparison.
ANSWERS = frozenset({tuple(tokens(t)) for t in (*SPOKEN.yes, *SPOKEN.no)}
                    | {p for p, (kind, _) in PHRASES.items() if kind == AFFIRM})


# What a lone word misheard as an answer most often was ("left" as "that's it")
DIRECTION_WORDS = ("left", "right", "front", "back")


def bare_answer(text: str) -> bool:
    """`text` is an answer's wording and nothing else ("yes", "that's it", "no, not there")."""
    return tuple(tokens(text)) in ANSWERS


def written(text: str) -> str:
    """A parser-style text ("no to the left") as Whisper writes it (" No, to the left.")."""
    words = text.split()
    if not words:
        return ""
    opening = [k for k in range(1, len(words))
               if tuple(tokens(" ".join(words[:k]))) in ANSWERS and not words[k - 1].endswith(",")]
    if opening:
        words[opening[-1] - 1] += ","
    out = " ".join(words)
    return " " + out[0].upper() + out[1:] + "."


class Rescorer:
    """Scores texts under Whisper for one utterance's audio and picks pocketsphinx's
    sentence when Whisper agrees closely enough."""

    def __init__(self, model: Any, tokenizer: Any, objects: Sequence[str],
                 synonyms: Mapping[str, str] | None, margin: float, answer_margin: float) -> None:
        self.model = model
        self.tokenizer = tokenizer
        self.margin = margin
        self.answer_margin = answer_margin
        self.known = (words_of(objects, synonyms) | NO_HEARD_AS
                      | {w for near in HEARD_AS.values() for w in near}
                      | {w for t in SPOKEN.texts() for w in tokens(t)})

    def whole(self, text: str) -> bool:
        """Every word of `text` is one the parser knows."""
        return all(w in self.known for w in tokens(text) if w != ",")

    def scores(self, encoded: Encoded, texts: Sequence[str]) -> list[float]:
        """Whisper's average log-probability per token of each text, given the utterance's
        encoder output (`WhisperRecognizer.encode`, the one its text was decoded from): the
        texts teacher-forced in one batch."""
        import ctranslate2

        output, frames = encoded
        batch = ctranslate2.StorageView.from_array(
            np.ascontiguousarray(np.repeat(output, len(texts), axis=0)))
        ids = [self.tokenizer.encode(written(t)) for t in texts]
        results = self.model.model.align(batch, list(self.tokenizer.sot_sequence), ids, frames)
        return [float(np.mean(np.log(np.maximum(1e-12, r.text_token_probs)))) for r in results]

    def choose(self, encoded: Encoded, free: str, heard: str) -> str | None:
        """pocketsphinx's sentence `heard` instead of Whisper's `free` text, or None (keep
        Whisper's). One that may hold a yes or a no must be within the narrower
        `answer_margin`: a misheard answer is the worst error."""
        if not heard or heard == free:
            return None
        own, other = self.scores(encoded, [free, heard])
        margin = self.answer_margin if may_hold_answer(heard) else self.margin
        return heard if other >= own - margin else None

    def answer_lead(self, encoded: Encoded, answer: str) -> float:
        """How much likelier Whisper finds a bare answer than the likeliest lone direction
        word, with no prompt (average token log-probability): the prompt's answers make
        Whisper write one for a muffled "left"; heard without it, a real answer leads by
        far."""
        own, *directions = self.scores(encoded, [answer, *DIRECTION_WORDS])
        return own - max(directions)
