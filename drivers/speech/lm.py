"""The recogniser's language model: a small n-gram model over the parser's words and the
scene's object names, trained on sentences from the `SPOKEN` phrasebook
(`placemate.runtime.vocabulary`).

Pure (no pocketsphinx): writes ARPA text that pocketsphinx loads. Absolute discounting
with back-off (Ney et al.), which a few thousand generated sentences are plenty for.
"""

from __future__ import annotations

import math
import random
import re
from collections import Counter, defaultdict
from collections.abc import Iterable, Mapping, Sequence

from placemate.runtime.messages import ROBOT_REF, Ref
from placemate.runtime.vocabulary import SPOKEN, sentence

BOS, EOS = "<s>", "</s>"


def spoken_words(text: str) -> list[str]:
    """Words as a recogniser says them: lower case, contractions kept ("that's" is one word
    with its own pronunciation; the parser expands it)."""
    return re.findall(r"[a-z]+(?:'[a-z]+)?", text.lower().replace("_", " ").replace("-", " "))


def template_words() -> set[str]:
    """Every word the sentence templates say, contractions as spoken."""
    return {w for t in SPOKEN.texts() for w in spoken_words(t)}


def _ngrams(words: Sequence[str], n: int) -> Iterable[tuple[str, ...]]:
    return (tuple(words[i : i + n]) for i in range(len(words) - n + 1))


# Direction words a person may say alone ("left!"); `bare_words` adds them as sentences.
BARE_WORDS = ("left", "right", "front", "back", "behind", "closer", "further")
BARE_SHARE = 0.1  # of the training sentences


def training_sentences(
    objects: Sequence[str],
    synonyms: Mapping[str, str] | None,
    n: int = 4000,
    seed: int = 0,
    bare_words: bool = False,
) -> list[list[str]]:
    """Tokenised training sentences: generated answers and references over the scene's
    objects, synonyms spoken as themselves; with `bare_words`, a tenth of them a single
    direction word."""
    rng = random.Random(seed)
    names = list(objects) + [s for s, target in (synonyms or {}).items() if target != ROBOT_REF]
    canonical = {s: t for s, t in (synonyms or {}).items()}
    pool = [Ref(d, ROBOT_REF) for d in SPOKEN.robot] + [
        Ref(d, o) for d in SPOKEN.objects for o in names
    ]
    out: list[list[str]] = []
    if bare_words:
        out += [[BARE_WORDS[i % len(BARE_WORDS)]] for i in range(int(BARE_SHARE * n))]
    while len(out) < n:
        answer = rng.choice([True, False, None])
        k = rng.choice([0, 1, 1, 1, 2, 2, 3]) if answer is not None else rng.choice([1, 1, 2, 3])
        refs = list(dict.fromkeys(rng.sample(pool, k)))
        text = sentence(answer, [Ref(r.dir, canonical.get(r.ref, r.ref)) for r in refs], SPOKEN, rng)
        if text is None:
            continue
        # synonyms are spoken as themselves: put a synonym back in place of its target
        for spoken, target in canonical.items():
            if target in text and rng.random() < 0.5:
                text = text.replace(target, spoken)
        out.append(spoken_words(text))
    return out


def arpa(sentences: Iterable[Sequence[str]], vocabulary: Iterable[str], order: int = 3,
         discount: float = 0.5) -> str:
    """An ARPA back-off n-gram model. Every word of `vocabulary` gets at least a smoothed
    unigram, so the recogniser can say it even if no training sentence does."""
    counts: list[Counter[tuple[str, ...]]] = [Counter() for _ in range(order + 1)]
    for s in sentences:
        padded = [BOS, *s, EOS]
        for n in range(1, order + 1):
            counts[n].update(_ngrams(padded, n))
    vocab = sorted(set(vocabulary) | {w for (w,) in counts[1]} - {BOS})
    # unigrams: add-one smoothed, <s> never predicted
    total = sum(c for (w,), c in counts[1].items() if w != BOS) + len(vocab)
    probs: list[dict[tuple[str, ...], float]] = [{} for _ in range(order + 1)]
    for w in vocab:
        probs[1][(w,)] = (counts[1][(w,)] + 1) / total
    probs[1][(BOS,)] = 0.0
    backoff: list[dict[tuple[str, ...], float]] = [{} for _ in range(order + 1)]
    for n in range(2, order + 1):
        followers: dict[tuple[str, ...], list[tuple[str, int]]] = defaultdict(list)
        for gram, c in counts[n].items():
            followers[gram[:-1]].append((gram[-1], c))
        for ctx, fs in followers.items():
            ctx_total = sum(c for _, c in fs)
            lower_ctx = ctx[1:]
            mass = discount * len(fs) / ctx_total
            seen_p = 0.0
            seen_lower = 0.0
            for w, c in fs:
                lower = _prob(probs, backoff, (*lower_ctx, w))
                p = (c - discount) / ctx_total + mass * lower
                probs[n][(*ctx, w)] = p
                seen_p += p
                seen_lower += lower
            backoff[n - 1][ctx] = max(1e-12, 1.0 - seen_p) / max(1e-12, 1.0 - seen_lower)
    lines = ["\\data\\"]
    lines += [f"ngram {n}={len(probs[n])}" for n in range(1, order + 1)]
    for n in range(1, order + 1):
        lines += ["", f"\\{n}-grams:"]
        for gram, p in sorted(probs[n].items()):
            logp = -99.0 if p <= 0 else math.log10(p)
            text = f"{logp:.6f} {' '.join(gram)}"
            if n < order and gram in backoff[n]:
                text += f" {math.log10(backoff[n][gram]):.6f}"
            lines.append(text)
    lines += ["", "\\end\\", ""]
    return "\n".join(lines)


def _prob(probs: list[dict[tuple[str, ...], float]], backoff: list[dict[tuple[str, ...], float]],
          gram: tuple[str, ...]) -> float:
    """P(gram[-1] | gram[:-1]) from the orders computed so far, backing off."""
    n = len(gram)
    if n == 1:
        return probs[1].get(gram, 0.0)
    if gram in probs[n]:
        return probs[n][gram]
    return backoff[n - 1].get(gram[:-1], 1.0) * _prob(probs, backoff, gram[1:])
