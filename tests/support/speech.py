"""What the recogniser tests share: the real clips' folder, a scene, and what a recogniser
understood in some audio, taken as the speech process takes it."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from placemate.processes.speech.main import sure_of_answer
from placemate.processes.speech.parser import parse
from placemate.runtime.messages import ROBOT_REF, Ref

AUDIO = Path(__file__).resolve().parents[1] / "data" / "audio"
OBJECTS = ("bowl", "fork", "spoon", "cup")
SYNONYMS = {"box": ROBOT_REF}


def understood(recognizer: Any, samples: np.ndarray) -> tuple[bool | None, set[Ref]]:
    """The answer and references of everything accepted in `samples` (the last answer
    wins), dropping what the speech process drops: rejected utterances, unsure answers."""
    affirm: bool | None = None
    refs: set[Ref] = set()
    for h in recognizer.utterances(samples):
        e = parse(h.text, OBJECTS, SYNONYMS)
        if h.rejected or not sure_of_answer(e, h, OBJECTS, SYNONYMS):
            continue
        affirm = e.affirm if e.affirm is not None else affirm
        refs.update(e.refs)
    return affirm, refs
