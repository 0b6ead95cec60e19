"""A process's connection to the bus and its event loop.

Every handler and timer of a node runs on the thread that called `run()`, one at a
time, so process logic needs no locks. The node has one zenoh subscriber, whose samples
zenoh keeps in a bounded ring in Rust: zenoh's receiving thread never runs Python, and the
loop thread blocks on the ring and dispatches each sample by a table of its key. With one
subscriber, messages from one publisher reach the loop in their order on the wire across
all keys (with one subscriber per key they need not). The subscriber covers what the node
subscribes to: the keys under the longest prefix its subscriptions share (the arm:
`arm/command` only; most processes: the whole namespace), widened by each subscription
outside it (samples that arrive while it is redeclared are missed, as if that
subscription came a moment later). When the ring is full zenoh drops the oldest sample;
a node that covers the whole namespace counts what was lost from the gaps in each
publisher's `seq`. Driver threads hand work to the loop with `post()`.

Streams of sensor frames are published batched by zenoh; every other message is sent at
once (express).
"""

from __future__ import annotations

import contextlib
import heapq
import itertools
import logging
import os
import threading
import time
import uuid
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, TypeVar

import msgpack
import zenoh

from placemate.runtime import bus as busmod
from placemate.runtime.config import BusConfig
from placemate.runtime.messages import (
    MAX_PAYLOAD,
    CameraImage,
    Header,
    Message,
    MessageError,
    Skeleton,
    decode,
    encode,
    peek_origin,
)
from placemate.runtime.owners import Identities

M = TypeVar("M")
Handler = Callable[[M, Header], None]
Deliver = Callable[[str, bytes], None]
QUEUE_DEPTH = 4096
# Sensor frames: published at a high rate, where zenoh's batching (a message queued while the
# link is busy goes out with the next ones, from zenoh's own thread) costs the publisher ~1 us
# a message instead of the ~9 us of an express put's write, and delays one by ~10 us.
STREAM_TYPES: tuple[type[Any], ...] = (Skeleton, CameraImage)
MAX_KEYS_CACHED = 1024  # distinct keys (and publishers) remembered; a flood of new ones clears them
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


class _Waker:
    """Wakes the loop (blocked on zenoh's ring) by putting an empty sample on the node's own
    wake key, visible only inside the session: now (`wake`) or at a time (`wake_at`, for
    timers; a thread sleeps until then)."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self._session = session
        self._pub = self._declare(key)
        self._pub_lock = threading.Lock()  # a put from another thread must not meet close's undeclare
        self._cond = threading.Condition()
        self._due: float | None = None
        self._closed = False
        self._thread = threading.Thread(target=self._sleep, name="node-timers", daemon=True)
        self._thread.start()

    def _declare(self, key: str) -> Any:
        return self._session.declare_publisher(key, allowed_destination=zenoh.Locality.SESSION_LOCAL)

    def retarget(self, key: str) -> None:
        """Wake through `key` from now on (the subscriber now covers it)."""
        with self._pub_lock:
            old, self._pub = self._pub, self._declare(key)
            old.undeclare()

    def wake(self) -> None:
        with self._pub_lock:
            if self._closed:  # no loop is left to wake
                return
            with contextlib.suppress(zenoh.ZError):
                self._pub.put(b"")

    def wake_at(self, due: float | None) -> None:
        if due == self._due:
            return
        with self._cond:
            self._due = due
            self._cond.notify()

    def _sleep(self) -> None:
        with self._cond:
            while not self._closed:
                if self._due is None:
                    self._cond.wait()
                    continue
                left = self._due - time.monotonic()
                if left > 0:
                    self._cond.wait(left)
                    continue
                self._due = None
                self.wake()

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify()
        self._thread.join(timeout=2)
        with self._pub_lock:
            self._pub.undeclare()


class Node:
    """Typed publish/subscribe under a namespace, liveliness, timers, one loop thread."""

    def __init__(self, name: str, ns: str, bus: BusConfig, ids: Identities | None = None) -> None:
        """`ids`: the deploy file's identities, for a router that enforces the owner table."""
        self.name = name
        self.ns = ns
        self.session = busmod.open_session(bus, name, ns, ids)
        self._prefix = len(ns) + 1
        # key expression (relative) -> deliver(key, payload); the table maps a concrete key
        # to its delivers, computed once per key
        self._subscriptions: list[tuple[zenoh.KeyExpr, Deliver]] = []
        self._table: dict[str, tuple[Deliver, ...]] = {}
        self._loop_id = uuid.uuid4().hex
        self._cover: str | None = None  # what the subscriber covers, relative: None = only wake-ups
        self._wake_keys = {self._wake_key_under(None)}
        self._subscriber = self._declare_ring(None)
        # the rings the loop reads, in order: all but the last are undeclared, drained first
        self._rings: deque[Any] = deque([self._subscriber.handler])
        self._waker = _Waker(self.session, self._wake_key_under(None))
        self._posted: deque[Callable[[], None]] = deque()
        self._timers: list[_Timer] = []
        self._order = itertools.count()
        self._stop = threading.Event()
        self._seq = 0
        self._last_seq: dict[str, int] = {}
        self._publishers: dict[str, Any] = {}
        self._undeclare: list[Any] = []
        self._token: Any = None
        self._closed = False
        self.rejected: Counter[tuple[str, str]] = Counter()
        self.dropped = 0
        self._stats_extra: Callable[[], dict[str, Any]] | None = None
        self._stats_served = False

    # --- publishing ---

    def _publisher(self, suffix: str, express: bool = True) -> Any:
        """The key's publisher: express (each message written at once, on the caller's thread)
        or batched by zenoh's own thread (`STREAM_TYPES`)."""
        pub = self._publishers.get(suffix)
        if pub is None:
            pub = self.session.declare_publisher(
                busmod.key(self.ns, suffix),
                encoding=zenoh.Encoding("application/msgpack"),
                congestion_control=zenoh.CongestionControl.BLOCK,
                express=express,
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
        self._publisher(msg.KEY if suffix is None else suffix, type(msg) not in STREAM_TYPES).put(encode(msg, h))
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

        def deliver(_key: str, data: bytes) -> None:
            try:
                header, msg = decode(msg_type, data)  # type: ignore[type-var]
            except MessageError as e:
                self.reject(kind, _source_of(data), str(e))
                return
            if sources and header.src not in sources:
                self.reject(kind, header.src, f"src: only {', '.join(sources)} may publish this here")
                return
            handler(msg, header)

        self._add(key_suffix, deliver)

    def subscribe_raw(self, key_expr: str, handler: Callable[[str, bytes], None]) -> None:
        """Every sample under a key expression (relative to the namespace), undecoded; like
        every subscription, a payload over `MAX_PAYLOAD` bytes is rejected before it."""
        self._add(key_expr, handler)

    def _add(self, key_expr: str, deliver: Deliver) -> None:
        expr = zenoh.KeyExpr(busmod.key(self.ns, key_expr))
        self._subscriptions.append((expr, deliver))
        self._table = {}  # recomputed key by key as samples arrive
        if self._cover is None:
            self._widen(_cover(_literal_chunks(key_expr)))
        elif not zenoh.KeyExpr(busmod.key(self.ns, self._cover)).includes(expr):
            self._widen(_cover(_common(_literal_chunks(self._cover), _literal_chunks(key_expr))))

    def cover_namespace(self) -> None:
        """Make the subscriber cover the whole namespace now, so that subscriptions made while
        the loop runs (a client's) never redeclare it."""
        if self._cover != "**":
            self._widen("**")

    def _wake_key_under(self, cover: str | None) -> str:
        base = "" if cover is None else cover.removesuffix("**")
        return busmod.key(self.ns, f"{base}_loop/{self._loop_id}")

    def _declare_ring(self, cover: str | None) -> Any:
        expr = self._wake_key_under(None) if cover is None else busmod.key(self.ns, cover)
        return self.session.declare_subscriber(expr, zenoh.handlers.RingChannel(QUEUE_DEPTH))

    def _widen(self, cover: str) -> None:
        """Redeclare the subscriber over `cover`. The old one is undeclared first (so no
        sample comes twice); the loop drains what it holds, then reads the new one."""
        self._subscriber.undeclare()  # a loop blocked on its ring wakes up
        self._cover = cover
        self._last_seq = {}  # what it missed before is not lost
        wake_key = self._wake_key_under(cover)
        self._wake_keys.add(wake_key)
        self._subscriber = self._declare_ring(cover)
        self._rings.append(self._subscriber.handler)
        self._waker.retarget(wake_key)

    def _delivers(self, key: str) -> tuple[Deliver, ...]:
        found = self._table.get(key)
        if found is None:
            if len(self._table) >= MAX_KEYS_CACHED:
                self._table = {}
            ke = zenoh.KeyExpr(key)
            found = tuple(d for expr, d in self._subscriptions if expr.intersects(ke))
            self._table[key] = found
        return found

    def reject(self, kind: str, src: str, reason: str) -> None:
        """Count a rejected message; log the first of each source and kind."""
        k = (src, kind)
        if self.rejected[k] == 0:
            log.warning("rejected %s from %s: %s (further ones are counted, not logged)", kind, src, reason)
        self.rejected[k] += 1

    def post(self, fn: Callable[[], None]) -> None:
        """Run `fn` on the loop thread (thread-safe; from drivers' threads); never dropped.
        It runs after the samples that were waiting when it was posted."""
        self._posted.append(fn)
        self._waker.wake()

    # --- liveliness, queryables, queries ---

    def declare_alive(self) -> None:
        self._token = self.session.liveliness().declare_token(busmod.alive_key(self.ns, self.name))

    def watch_alive(self, on_change: Callable[[str, bool], None]) -> None:
        """`on_change(process, alive)` on the loop for every liveliness change (with history)."""
        prefix = busmod.alive_key(self.ns, "")

        def on_sample(sample: zenoh.Sample) -> None:
            process = str(sample.key_expr)[len(prefix) :]
            alive = sample.kind == zenoh.SampleKind.PUT
            self.post(lambda: on_change(process, alive))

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
                               "dropped": self.dropped, "pid": os.getpid()}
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
        """Dispatch samples, posted work and timers until `stop()`.

        Posted work runs when its wake-up sample comes out of the ring (so after the samples
        that were waiting before it) or when the ring is empty, whichever is first."""
        while not self._stop.is_set():
            self._run_timers()
            if self._stop.is_set():
                break
            ring = self._rings[0]
            if len(self._rings) > 1:  # an undeclared subscriber: take what it still holds
                sample = _take(ring)
                if sample is None:
                    self._rings.popleft()
                    continue
            elif self._posted:
                sample = _take(ring)
                if sample is None:
                    self._run_posted()
                    continue
            else:
                self._waker.wake_at(self._timers[0].due if self._timers else None)
                try:
                    sample = ring.recv()
                except zenoh.ZError:  # undeclared while the loop waited: widened, or closing
                    continue
                self._dispatch(sample)
                self._drain(ring)
                continue
            self._dispatch(sample)

    def _drain(self, ring: Any) -> None:
        """Dispatch the samples already waiting in `ring` without the loop's bookkeeping per
        sample, until it is empty, a timer falls due or `stop()` (a burst's samples: ~1 us
        less each)."""
        timers = self._timers
        while not self._stop.is_set() and not (timers and timers[0].due <= time.monotonic()):
            sample = _take(ring)
            if sample is None:
                return
            self._dispatch(sample)

    def _run_timers(self) -> None:
        now = time.monotonic()
        while self._timers and self._timers[0].due <= now:
            t = heapq.heappop(self._timers)
            if t.cancelled:
                continue
            if t.period is not None:
                t.due = max(t.due + t.period, now)
                heapq.heappush(self._timers, t)
            t.fn()

    def _run_posted(self) -> None:
        for _ in range(len(self._posted)):
            self._posted.popleft()()

    def _dispatch(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        if key in self._wake_keys:
            self._run_posted()
            return
        delivers = self._delivers(key)
        payload = sample.payload
        size = len(payload)
        if size > MAX_PAYLOAD:  # rejected on its length: never copied out of zenoh or unpacked
            if delivers:
                self.reject(key[self._prefix :], "?",
                            f"<payload>: {size} bytes is over the {MAX_PAYLOAD}-byte limit")
            return
        data = payload.to_bytes()
        if self._cover == "**":
            self._count_lost(data)
        for deliver in delivers:
            deliver(key, data)

    def _count_lost(self, data: bytes) -> None:
        """Count the messages of a publisher that never reached the loop: its `seq` grows by
        one per message on any key, and this subscriber sees every key of the namespace. (One
        that covers less, the arm's, cannot tell a drop from a message on a key it does not
        get, and counts none.)"""
        origin = peek_origin(data)
        if origin is None:
            return
        src, seq = origin
        last = self._last_seq.get(src)
        if last is None and len(self._last_seq) >= MAX_KEYS_CACHED:
            self._last_seq = {}  # a flood of made-up names
        if last is not None and seq > last + 1:
            self.dropped += seq - last - 1
        self._last_seq[src] = seq  # a smaller seq: the publisher restarted

    def stop(self) -> None:
        """Make `run()` return (safe from any thread and from signal handlers)."""
        self._stop.set()
        if not self._closed:
            self._waker.wake()

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        self._waker.close()
        self._subscriber.undeclare()
        for d in self._undeclare:
            d.undeclare()
        if self._token is not None:
            self._token.undeclare()
        for p in self._publishers.values():
            p.undeclare()
        self.session.close()


def _take(handler: Any) -> zenoh.Sample | None:
    """The next sample if one is waiting (None if none, or the subscriber is closed)."""
    try:
        sample: zenoh.Sample | None = handler.try_recv()
    except zenoh.ZError:
        return None
    return sample


def _literal_chunks(key_expr: str) -> list[str]:
    """A key expression's chunks before its first wildcard."""
    chunks = []
    for chunk in key_expr.split("/"):
        if "*" in chunk or "$" in chunk:
            break
        chunks.append(chunk)
    return chunks


def _common(a: list[str], b: list[str]) -> list[str]:
    n = 0
    while n < min(len(a), len(b)) and a[n] == b[n]:
        n += 1
    return a[:n]


def _cover(chunks: list[str]) -> str:
    """Everything under the chunks: `arm/command/**` includes `arm/command` itself."""
    return "/".join([*chunks, "**"])


def _source_of(data: bytes) -> str:
    """The `src` of a payload that failed validation, if it can be read at all."""
    try:
        m = msgpack.unpackb(data, raw=False)
    except Exception:
        return "?"
    if isinstance(m, dict) and isinstance(m.get("src"), str) and len(m["src"]) <= 64:
        return str(m["src"])
    return "?"
