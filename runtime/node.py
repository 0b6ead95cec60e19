"""A process's connection to the bus and its event loop.

Every handler and timer of a node runs on the thread that called `run()`, one at a
time, so process logic needs no locks. zenoh's callbacks only put the raw sample on
a bounded queue (dropping, and counting, when it is full): they never block zenoh.
Driver threads hand work to the loop with `post()`.
"""

from __future__ import annotations

import heapq
import itertools
import logging
import queue
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, TypeVar

import msgpack
import zenoh

from placemate.runtime import bus as busmod
from placemate.runtime.config import BusConfig
from placemate.runtime.messages import Header, Message, MessageError, decode, encode

M = TypeVar("M")
Handler = Callable[[M, Header], None]
QUEUE_DEPTH = 4096
log = logging.getLogger("placemate.node")


@dataclass(order=True)
class _Timer:
    due: float
    order: int
    fn: Callable[[], None] = field(compare=False)
    period: float | None = field(compare=False, default=None)
    cancelled: bool = field(compare=False, default=False)

    def cancel(self) -> None:
        self.cancelled = True


class Node:
    """Typed publish/subscribe under a namespace, liveliness, timers, one loop thread."""

    def __init__(self, name: str, ns: str, bus: BusConfig) -> None:
        self.name = name
        self.ns = ns
        self.session = busmod.open_session(bus, name, ns)
        # SimpleQueue is C-implemented: a hand-off costs a few microseconds. Its depth is
        # bounded by counting, so a flood from the network drops instead of growing memory.
        self._events: queue.SimpleQueue[Callable[[], None]] = queue.SimpleQueue()
        self._pending = 0
        self._pending_lock = threading.Lock()
        self._timers: list[_Timer] = []
        self._order = itertools.count()
        self._stop = threading.Event()
        self._seq = 0
        self._publishers: dict[str, Any] = {}
        self._undeclare: list[Any] = []
        self._token: Any = None
        self._closed = False
        self.rejected: Counter[tuple[str, str]] = Counter()
        self.dropped = 0
        self._stats_extra: Callable[[], dict[str, Any]] | None = None
        self._stats_served = False

    # --- publishing ---

    def _publisher(self, suffix: str) -> Any:
        pub = self._publishers.get(suffix)
        if pub is None:
            pub = self.session.declare_publisher(
                busmod.key(self.ns, suffix),
                encoding=zenoh.Encoding("application/msgpack"),
                congestion_control=zenoh.CongestionControl.BLOCK,
                express=True,
            )
            self._publishers[suffix] = pub
        return pub

    def header(self) -> Header:
        h = Header(stamp=time.time(), src=self.name, seq=self._seq)
        self._seq += 1
        return h

    def publish(self, msg: Message, *, suffix: str | None = None) -> Header:
        """Encode and put a message on its key (or `suffix`); returns the header it carried."""
        h = self.header()
        self._publisher(msg.KEY if suffix is None else suffix).put(encode(msg, h))
        return h

    def publish_raw(self, suffix: str, payload: bytes) -> None:
        """Put bytes as they are (tests and fuzzers of the wire contract use this)."""
        self._publisher(suffix).put(payload)

    # --- subscribing ---

    def subscribe(self, msg_type: type[M], handler: Handler[M], *, suffix: str | None = None,
                  sources: tuple[str, ...] = ()) -> None:
        """Call `handler(msg, header)` on the loop for every valid message of the type.

        With `sources`, messages whose `src` is not one of them are rejected too: a process
        takes its commands and its peers' states only from the process that owns them."""
        key_suffix = suffix if suffix is not None else msg_type.KEY  # type: ignore[attr-defined]
        kind = key_suffix

        def deliver(data: bytes) -> None:
            try:
                header, msg = decode(msg_type, data)  # type: ignore[type-var]
            except MessageError as e:
                self.reject(kind, _source_of(data), str(e))
                return
            if sources and header.src not in sources:
                self.reject(kind, header.src, f"src: only {', '.join(sources)} may publish this here")
                return
            handler(msg, header)

        def on_sample(sample: zenoh.Sample) -> None:
            data = busmod.payload_bytes(sample)
            self._enqueue(lambda: deliver(data))

        sub = self.session.declare_subscriber(busmod.key(self.ns, key_suffix), _direct(on_sample))
        self._undeclare.append(sub)

    def subscribe_raw(self, key_expr: str, handler: Callable[[str, bytes], None]) -> None:
        """Every sample under a key expression (relative to the namespace), undecoded."""

        def on_sample(sample: zenoh.Sample) -> None:
            k = str(sample.key_expr)
            data = busmod.payload_bytes(sample)
            self._enqueue(lambda: handler(k, data))

        self._undeclare.append(self.session.declare_subscriber(busmod.key(self.ns, key_expr), _direct(on_sample)))

    def reject(self, kind: str, src: str, reason: str) -> None:
        """Count a rejected message; log the first of each source and kind."""
        k = (src, kind)
        if self.rejected[k] == 0:
            log.warning("rejected %s from %s: %s (further ones are counted, not logged)", kind, src, reason)
        self.rejected[k] += 1

    def _enqueue(self, fn: Callable[[], None]) -> None:
        with self._pending_lock:
            if self._pending >= QUEUE_DEPTH:
                self.dropped += 1
                return
            self._pending += 1
        self._events.put(fn)

    def post(self, fn: Callable[[], None]) -> None:
        """Run `fn` on the loop thread (thread-safe; from drivers' threads); never dropped."""
        with self._pending_lock:
            self._pending += 1
        self._events.put(fn)

    # --- liveliness, queryables, queries ---

    def declare_alive(self) -> None:
        self._token = self.session.liveliness().declare_token(busmod.alive_key(self.ns, self.name))

    def watch_alive(self, on_change: Callable[[str, bool], None]) -> None:
        """`on_change(process, alive)` on the loop for every liveliness change (with history)."""
        prefix = busmod.alive_key(self.ns, "")

        def on_sample(sample: zenoh.Sample) -> None:
            process = str(sample.key_expr)[len(prefix) :]
            alive = sample.kind == zenoh.SampleKind.PUT
            self._enqueue(lambda: on_change(process, alive))

        sub = self.session.liveliness().declare_subscriber(prefix + "*", on_sample, history=True)
        self._undeclare.append(sub)

    def queryable(self, suffix: str, answer: Callable[[], bytes]) -> None:
        """Answer queries on `ns/suffix` with `answer()`; it runs on zenoh's thread, so it
        must only read state that is safe to read from there."""
        full = busmod.key(self.ns, suffix)

        def on_query(query: zenoh.Query) -> None:
            try:
                query.reply(full, answer())
            except Exception:
                log.exception("answering a query on %s failed", full)

        self._undeclare.append(self.session.declare_queryable(full, on_query))

    def query(self, suffix: str, timeout: float = 2.0) -> list[tuple[str, bytes]]:
        replies = self.session.get(busmod.key(self.ns, suffix), timeout=timeout)
        out = []
        for reply in replies:
            if reply.ok is not None:
                out.append((str(reply.ok.key_expr), busmod.payload_bytes(reply.ok)))
        return out

    def serve_stats(self, extra: Callable[[], dict[str, Any]] | None = None) -> None:
        """Answer `ns/stats/<name>` with rejected and dropped counts (and `extra()`)."""
        if extra is not None:
            self._stats_extra = extra
        if not self._stats_served:
            self._stats_served = True
            self.queryable(busmod.stats_key(self.ns, self.name)[len(self.ns) + 1 :], self._stats_payload)

    def stats(self) -> dict[str, Any]:
        rejected: dict[str, int] = {}
        for (src, kind), n in list(self.rejected.items()):
            rejected[f"{kind} from {src}"] = n
        out: dict[str, Any] = {"rejected": rejected, "rejected_total": sum(rejected.values()),
                               "dropped": self.dropped}
        if self._stats_extra is not None:
            out.update(self._stats_extra())
        return out

    def _stats_payload(self) -> bytes:
        data: bytes = msgpack.packb(self.stats(), use_bin_type=True)
        return data

    # --- timers and the loop ---

    def after(self, delay: float, fn: Callable[[], None]) -> _Timer:
        t = _Timer(time.monotonic() + delay, next(self._order), fn)
        heapq.heappush(self._timers, t)
        return t

    def every(self, period: float, fn: Callable[[], None]) -> _Timer:
        t = _Timer(time.monotonic() + period, next(self._order), fn, period)
        heapq.heappush(self._timers, t)
        return t

    def run(self) -> None:
        """Dispatch events and timers until `stop()`."""
        while not self._stop.is_set():
            now = time.monotonic()
            while self._timers and self._timers[0].due <= now:
                t = heapq.heappop(self._timers)
                if t.cancelled:
                    continue
                if t.period is not None:
                    t.due = max(t.due + t.period, now)
                    heapq.heappush(self._timers, t)
                t.fn()
            wait = 0.05
            if self._timers:
                wait = min(wait, max(0.0, self._timers[0].due - time.monotonic()))
            try:
                fn = self._events.get(timeout=wait)
            except queue.Empty:
                continue
            with self._pending_lock:
                self._pending -= 1
            fn()

    def stop(self) -> None:
        """Make `run()` return (safe from any thread and from signal handlers)."""
        self._stop.set()

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        for d in self._undeclare:
            d.undeclare()
        if self._token is not None:
            self._token.undeclare()
        for p in self._publishers.values():
            p.undeclare()
        self.session.close()


def _direct(fn: Callable[[zenoh.Sample], None]) -> zenoh.handlers.Callback[zenoh.Sample]:
    """Run `fn` on zenoh's receiving thread. Ours only copy the payload onto the loop's
    queue (never blocking), which saves the extra Python thread hop of zenoh's default."""
    return zenoh.handlers.Callback(fn, indirect=False)


def _source_of(data: bytes) -> str:
    """The `src` of a payload that failed validation, if it can be read at all."""
    try:
        m = msgpack.unpackb(data, raw=False)
    except Exception:
        return "?"
    if isinstance(m, dict) and isinstance(m.get("src"), str) and len(m["src"]) <= 64:
        return str(m["src"])
    return "?"
