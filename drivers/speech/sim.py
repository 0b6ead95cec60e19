"""The `sim` speech driver: the simulated person's replies.

At a trial's start and after each `planner/action` of step k (`drivers.sim.follower`), the
person (`drivers.sim.person`) says what it says in step k + 1, `delay` seconds later: a yes/no about a hovered cell and
referring expressions. With `audio = false` the sentence is delivered as text; with
`audio = true` espeak-ng speaks it, noise is added and pocketsphinx recognises it, so the
planner gets what the recogniser heard, mistakes included.
"""

from __future__ import annotations

import heapq
import logging
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from placemate.drivers.sim.follower import Cue, TrialFollower
from placemate.drivers.sim.person import SimulatedPerson
from placemate.drivers.speech import Heard, SceneInfo, SimSpeechConfig, recognizer_config
from placemate.runtime.grid import Grid
from placemate.runtime.messages import Action, TrialControl


@dataclass(order=True)
class _Reply:
    due: float
    seq: int
    cue: Cue = field(compare=False)


class SimSpeech:
    def __init__(self, config: SimSpeechConfig, scene: SceneInfo, cache_dir: Path | None,
                 log: logging.Logger) -> None:
        self.config = config
        self.scene = scene
        self.log = log
        self.objects = dict(scene.objects)
        self.recognizer: Any = None
        if config.audio:
            from placemate.drivers.speech.recognizer import Recognizer
            from placemate.drivers.speech.synth import require

            require("espeak-ng")
            require("sox")
            self.recognizer = Recognizer(tuple(self.objects), scene.synonyms,
                                         recognizer_config(config), cache_dir)
        self._lock = threading.Condition()
        self._follower = TrialFollower(Grid(scene.table.size, scene.table.grid), self.objects, self, log)
        self._queue: list[_Reply] = []
        self._seq = 0
        self._stop = False
        self._thread: threading.Thread | None = None
        self.spoken = 0

    def set_objects(self, objects: Sequence[str]) -> None:
        """The person's objects come from the deploy file's scene; a scene message with other
        names is logged (the simulated person cannot see them)."""
        if set(objects) != set(self.objects):
            self.log.warning("scene objects %s differ from the deploy file's; the simulated "
                             "person keeps %s", ", ".join(objects), ", ".join(self.objects))

    # --- from the process adapter (the node's loop thread) ---

    def on_trial(self, control: TrialControl) -> None:
        with self._lock:
            self._follower.on_trial(control)

    def on_action(self, action: Action) -> None:
        with self._lock:
            self._follower.on_action(action)

    # --- the person, rendered (called by the follower, under the lock) ---

    def person_step(self, person: SimulatedPerson, cue: Cue) -> None:
        """The person replies to the step `delay` seconds from now."""
        self._seq += 1
        heapq.heappush(self._queue, _Reply(time.monotonic() + self.config.delay, self._seq, cue))
        self._lock.notify()

    def person_gone(self) -> None:
        self._queue.clear()

    # --- the driver's thread ---

    def start(self, on_heard: Callable[[Heard], None]) -> None:
        self._thread = threading.Thread(target=self._run, args=(on_heard,), name="speech-sim",
                                        daemon=True)
        self._thread.start()

    def _next(self) -> tuple[_Reply, SimulatedPerson] | None:
        with self._lock:
            while not self._stop:
                if self._queue:
                    wait = self._queue[0].due - time.monotonic()
                    if wait <= 0:
                        reply = heapq.heappop(self._queue)
                        person = self._follower.person
                        if person is not None and reply.cue.trial == self._follower.trial:
                            return reply, person
                        continue
                    self._lock.wait(wait)
                else:
                    self._lock.wait()
        return None

    def _run(self, on_heard: Callable[[Heard], None]) -> None:
        while (item := self._next()) is not None:
            reply, person = item
            cue = reply.cue
            text, _answer, _refs = person.speech(cue.step, cue.action, cue.held_xy)
            if text is None:
                continue
            self.spoken += 1
            for heard in self.hear(text):
                with self._lock:
                    current = self._follower.trial == cue.trial
                if current:
                    on_heard(heard)

    def hear(self, text: str) -> list[Heard]:
        """What the speech process hears when the person says `text`."""
        if self.recognizer is None:
            now = time.time()
            return [Heard(text, 1.0, now, now, time.monotonic())]
        from placemate.drivers.speech.synth import speak, with_noise

        audio = with_noise(speak(text, self.config.voice_name, self.config.voice_speed),
                           self.config.snr_db, seed=self.spoken)
        wall0 = time.time()
        out = []
        for h in self.recognizer.utterances(audio):
            out.append(Heard(h.text, h.confidence, wall0 + h.start, wall0 + max(h.start, h.end),
                             time.monotonic(), h.rejected))
        if not out:
            self.log.info("the recogniser heard nothing in %r", text)
        return out

    def close(self) -> None:
        with self._lock:
            self._stop = True
            self._lock.notify()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
