"""The `sim` speech driver: the simulated person's replies (DESIGN §6).

At a trial's start and after each `planner/action` of step k, the person (drivers/person.py)
says what it says in step k + 1, `delay` seconds later: a yes/no about a hovered cell and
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
from typing import TYPE_CHECKING, Any

from placemate.drivers.speech import Heard, SceneInfo, SimSpeechConfig, recognizer_config
from placemate.runtime.messages import Action, TrialControl

if TYPE_CHECKING:
    from placemate.drivers.sim.person import SimulatedPerson


@dataclass(order=True)
class _Reply:
    due: float
    seq: int
    trial: int = field(compare=False)
    step: int = field(compare=False)
    action: Action | None = field(compare=False)
    held_xy: tuple[float, float] | None = field(compare=False)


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
        self._person: SimulatedPerson | None = None
        self._trial: int | None = None
        self._held: tuple[float, float] | None = None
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
            # Like the planner: a stop ends only the trial it names, and a repeated start
            # of the running trial changes nothing (neither may redirect the person).
            repeat = control.cmd == "start" and control.trial == self._trial
            foreign_stop = control.cmd == "stop" and control.trial != self._trial
            if repeat or foreign_stop:
                return
            self._queue.clear()
            if control.cmd == "stop" or control.scenario is None:
                if control.cmd == "start":
                    self.log.warning("trial %d has no scenario: the sim person is silent", control.trial)
                self._person, self._trial = None, None
                return
            from placemate.drivers.sim.person import SimulatedPerson
            from placemate.processes.planner.model import Grid

            grid = Grid(self.scene.table.size, self.scene.table.grid)
            self._person = SimulatedPerson(control.scenario, self.objects, grid)
            self._trial, self._held = control.trial, None
            self._schedule(0, None)

    def on_action(self, action: Action) -> None:
        with self._lock:
            if self._person is None or action.trial != self._trial:
                return
            if action.kind == "place":
                self._person, self._trial = None, None
                self._queue.clear()
                return
            if action.kind == "hover" and action.xy is not None:
                self._held = action.xy
            self._schedule(action.step + 1, action)

    def _schedule(self, step: int, action: Action | None) -> None:
        assert self._trial is not None
        self._seq += 1
        heapq.heappush(self._queue, _Reply(time.monotonic() + self.config.delay, self._seq,
                                           self._trial, step, action, self._held))
        self._lock.notify()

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
                        if self._person is not None and reply.trial == self._trial:
                            return reply, self._person
                        continue
                    self._lock.wait(wait)
                else:
                    self._lock.wait()
        return None

    def _run(self, on_heard: Callable[[Heard], None]) -> None:
        while (item := self._next()) is not None:
            reply, person = item
            text, _answer, _refs = person.speech(reply.step, reply.action, reply.held_xy)
            if text is None:
                continue
            self.spoken += 1
            for heard in self.hear(text):
                with self._lock:
                    current = self._trial == reply.trial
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
