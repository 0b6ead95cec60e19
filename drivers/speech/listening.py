"""What the audio drivers (`wav`, `mic`) share: a recogniser built for the scene's objects
and rebuilt when they change, run on a thread of its own until the driver is closed."""

from __future__ import annotations

import abc
import logging
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from placemate.drivers.speech import Heard, MicSpeechConfig, SceneInfo, WavSpeechConfig, make_recognizer


class Listening(abc.ABC):
    thread_name = "speech-audio"

    def __init__(self, config: WavSpeechConfig | MicSpeechConfig, scene: SceneInfo,
                 cache_dir: Path | None, log: logging.Logger) -> None:
        self.config = config
        self.log = log
        self.synonyms = dict(scene.synonyms)
        self.cache_dir = cache_dir
        self.objects = tuple(scene.objects)
        self.recognizer: Any = make_recognizer(config, self.objects, self.synonyms, cache_dir)
        self._lock = threading.Lock()
        self._new_objects: tuple[str, ...] | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def set_objects(self, objects: Sequence[str]) -> None:
        """A new scene: the vocabulary is rebuilt at the next point the driver can take it
        (between files, or between utterances)."""
        if tuple(objects) != self.objects:
            with self._lock:
                self._new_objects = tuple(objects)

    def rebuilt(self) -> bool:
        """Rebuild the recogniser if the scene changed; True if it did."""
        with self._lock:
            new, self._new_objects = self._new_objects, None
        if new is None:
            return False
        self.objects = new
        self.recognizer = make_recognizer(self.config, new, self.synonyms, self.cache_dir)
        self.log.info("vocabulary rebuilt for objects %s", ", ".join(new))
        return True

    def start(self, on_heard: Callable[[Heard], None]) -> None:
        self._thread = threading.Thread(target=self._run, args=(on_heard,), name=self.thread_name,
                                        daemon=True)
        self._thread.start()

    @abc.abstractmethod
    def _run(self, on_heard: Callable[[Heard], None]) -> None:
        """Hear until `_stop` is set."""

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
