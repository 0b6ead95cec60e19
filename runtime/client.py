"""A bus client for tools and tests: a node whose loop runs on a background thread,
inboxes that collect messages for waiting on them with a deadline, and liveliness."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterable
from typing import Any, Generic, TypeVar

from placemate.runtime.config import BusConfig
from placemate.runtime.messages import Header, Message
from placemate.runtime.node import Node

M = TypeVar("M")


class Inbox(Generic[M]):
    """Messages of one type as they arrive, for `get` with a predicate and a deadline."""

    def __init__(self) -> None:
        self.items: list[tuple[M, Header]] = []
        self._cond = threading.Condition()

    def put(self, msg: M, header: Header) -> None:
        with self._cond:
            self.items.append((msg, header))
            self._cond.notify_all()

    def get(self, pred: Callable[[M], bool] = lambda m: True, timeout: float = 10.0, start: int = 0) -> M:
        """The first message from index `start` on that satisfies `pred`."""
        return self.get_with_header(pred, timeout, start)[0]

    def get_with_header(self, pred: Callable[[M], bool] = lambda m: True, timeout: float = 10.0,
                        start: int = 0) -> tuple[M, Header]:
        deadline = time.monotonic() + timeout
        with self._cond:
            i = start
            while True:
                while i < len(self.items):
                    if pred(self.items[i][0]):
                        return self.items[i]
                    i += 1
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"no matching message within {timeout} s ({len(self.items)} received)")
                self._cond.wait(left)

    def messages(self) -> list[M]:
        with self._cond:
            return [m for m, _ in self.items]

    def __len__(self) -> int:
        with self._cond:
            return len(self.items)


class Client:
    """A node running on a background thread, with liveliness tracking."""

    def __init__(self, name: str, ns: str, bus: BusConfig) -> None:
        self.node = Node(name, ns, bus)
        self.node.cover_namespace()  # inboxes come and go while the loop runs
        self._alive: dict[str, bool] = {}
        self._alive_cond = threading.Condition()
        self.node.watch_alive(self._on_alive)
        self._thread = threading.Thread(target=self.node.run, name=f"{name}-loop", daemon=True)
        self._thread.start()

    def _on_alive(self, process: str, alive: bool) -> None:
        with self._alive_cond:
            self._alive[process] = alive
            self._alive_cond.notify_all()

    def alive(self, name: str) -> bool:
        with self._alive_cond:
            return self._alive.get(name, False)

    def alive_processes(self) -> list[str]:
        with self._alive_cond:
            return sorted(p for p, a in self._alive.items() if a)

    def wait_alive(self, names: Iterable[str], alive: bool = True, timeout: float = 30.0,
                   describe: Callable[[str], str] = lambda name: "") -> None:
        deadline = time.monotonic() + timeout
        with self._alive_cond:
            for name in names:
                while self._alive.get(name, False) != alive:
                    left = deadline - time.monotonic()
                    if left <= 0:
                        state = "alive" if alive else "gone"
                        raise TimeoutError(f"{name} not {state} within {timeout} s{describe(name)}")
                    self._alive_cond.wait(left)

    def inbox(self, msg_type: type[M], suffix: str | None = None, sources: tuple[str, ...] = ()) -> Inbox[M]:
        box: Inbox[M] = Inbox()
        self.node.subscribe(msg_type, box.put, suffix=suffix, sources=sources)
        return box

    def publish(self, msg: Message) -> None:
        """Publish from the loop thread (the node's sequence numbers stay in order)."""
        self.node.post(lambda: self._publish(msg))

    def _publish(self, msg: Message) -> None:
        self.node.publish(msg)

    def publish_raw(self, suffix: str, payload: bytes) -> None:
        self.node.post(lambda: self.node.publish_raw(suffix, payload))

    def close(self) -> None:
        self.node.stop()
        self._thread.join(timeout=5)
        self.node.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
