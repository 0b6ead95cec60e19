"""`placemate bench bus`: round-trip latency and throughput between two processes, for the
typed node (codec, validation, loop thread) beside raw zenoh (bytes in callbacks), both
measured in the same run over the same loopback router.

Beside them, the other ways of getting samples to a loop thread that were measured for the
node (issue 20), with the same codec and handlers: `queue`, the node before (a callback on
zenoh's receiving thread per key puts each payload on a bounded SimpleQueue the loop waits
on) and `fifo`, one wildcard subscriber into zenoh's FifoChannel (like the node's
RingChannel, but a full channel blocks zenoh's receiving thread instead of dropping). They
publish as the node does (express, sensor frames batched), and the designs take turns, block
by block and burst window by burst window, so that load from elsewhere hits all alike.
"""

from __future__ import annotations

import argparse
import os
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import zenoh

from placemate.runtime.bus import open_session
from placemate.runtime.config import BusConfig
from placemate.runtime.messages import JOINT_NAMES, ArmCommand, Header, Skeleton, decode, encode
from placemate.runtime.node import STREAM_TYPES, Node

ROUND_TRIPS = 3000
BLOCK = 300
WARMUP = 20
BURST = 20000
WINDOW = 1000  # skeletons in flight before waiting for the receiver's count
NS = "placemate/bench"
DESIGNS = ("typed", "queue", "fifo")  # typed: the node as it is


class QueueLoop:
    """The node's previous hand-off: per key a callback on zenoh's receiving thread that
    puts the payload on a SimpleQueue; the loop thread takes it, decodes and dispatches."""

    def __init__(self, name: str, bus: BusConfig) -> None:
        self.name = name
        self.session = open_session(bus)
        self.events: queue.SimpleQueue[Callable[[], None] | None] = queue.SimpleQueue()
        self.seq = 0
        self.pubs: dict[str, Any] = {}
        self.subs: list[Any] = []

    def subscribe(self, msg_type: type[Any], handler: Callable[[Any, Header], None], *, suffix: str) -> None:
        def deliver(data: bytes) -> None:
            header, msg = decode(msg_type, data)
            handler(msg, header)

        def on_sample(sample: zenoh.Sample) -> None:
            data = sample.payload.to_bytes()
            self.events.put(lambda: deliver(data))

        self.subs.append(self.session.declare_subscriber(f"{NS}/{suffix}",
                                                         zenoh.handlers.Callback(on_sample, indirect=False)))

    def publish(self, msg: Any, *, suffix: str) -> None:
        pub = self.pubs.get(suffix)
        if pub is None:  # express or batched as the node's would be
            pub = self.pubs[suffix] = self.session.declare_publisher(
                f"{NS}/{suffix}", express=type(msg) not in STREAM_TYPES,
                congestion_control=zenoh.CongestionControl.BLOCK)
        self.seq += 1
        pub.put(encode(msg, Header(time.time(), self.name, self.seq)))

    def run(self) -> None:
        while (fn := self.events.get()) is not None:
            fn()

    def stop(self) -> None:
        self.events.put(None)

    def close(self) -> None:
        for sub in self.subs:
            sub.undeclare()
        self.session.close()


class FifoLoop(QueueLoop):
    """One wildcard subscriber (over the design's keys) into zenoh's FifoChannel; the loop thread
    blocks on it and dispatches by a table of keys."""

    def __init__(self, name: str, bus: BusConfig) -> None:
        super().__init__(name, bus)
        self.table: dict[str, Callable[[bytes], None]] = {}
        # its own keys only: the other designs' bursts must not fill it while they run
        self.channel = self.session.declare_subscriber(f"{NS}/fifo/**", zenoh.handlers.FifoChannel(4096))
        self.stop_pub = self.session.declare_publisher(f"{NS}/fifo/_stop/{name}",
                                                       allowed_destination=zenoh.Locality.SESSION_LOCAL)
        self.stopping = False

    def subscribe(self, msg_type: type[Any], handler: Callable[[Any, Header], None], *, suffix: str) -> None:
        def deliver(data: bytes) -> None:
            header, msg = decode(msg_type, data)
            handler(msg, header)

        self.table[f"{NS}/{suffix}"] = deliver

    def run(self) -> None:
        recv = self.channel.handler.recv
        while not self.stopping:
            sample = recv()
            deliver = self.table.get(str(sample.key_expr))
            if deliver is not None:
                deliver(sample.payload.to_bytes())

    def stop(self) -> None:
        self.stopping = True
        self.stop_pub.put(b"")

    def close(self) -> None:
        self.channel.undeclare()
        super().close()


def make_loop(design: str, name: str, bus: BusConfig) -> Any:
    if design == "queue":
        return QueueLoop(name, bus)
    if design == "fifo":
        return FifoLoop(name, bus)
    return Node(name, NS, bus)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def skeleton() -> Skeleton:
    rng = np.random.default_rng(0)
    xyz = rng.random((len(JOINT_NAMES), 3))
    joints = {j: (float(p[0]), float(p[1]), float(p[2])) for j, p in zip(JOINT_NAMES, xyz, strict=True)}
    return Skeleton(user=1, joints=joints, confidence=dict.fromkeys(JOINT_NAMES, 1.0))


def serve(port: int, design: str) -> None:
    """The far side: echo pings, count a burst and say when all of it arrived."""
    bus = BusConfig(connect=(f"tcp/127.0.0.1:{port}",))
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    if design == "raw":
        session = open_session(bus)
        pong = session.declare_publisher(f"{NS}/raw/pong", express=True,
                                         congestion_control=zenoh.CongestionControl.BLOCK)
        count = [0]

        def on_burst(s: zenoh.Sample) -> None:
            if s.payload.to_bytes() == b"end":  # on the burst's own key, so it comes last
                pong.put(b"done %d" % count[0])
                count[0] = 0
            else:
                count[0] += 1

        subs = [session.declare_subscriber(f"{NS}/raw/ping", lambda s: pong.put(s.payload.to_bytes())),
                session.declare_subscriber(f"{NS}/raw/burst", on_burst)]
        token = session.liveliness().declare_token(f"{NS}/alive/raw")
        stop.wait()
        token.undeclare()
        for sub in subs:
            sub.undeclare()
        session.close()
        return
    node = make_loop(design, "echo", bus)
    received = [0]

    def on_skeleton(msg: Skeleton, header: Header) -> None:
        if msg.user == 0:  # the end of a burst, on its own key so that it comes last
            node.publish(ArmCommand(id=received[0], kind="home", xy=None), suffix=f"{design}/pong")
            received[0] = 0
        else:
            received[0] += 1

    def on_ping(msg: ArmCommand, header: Header) -> None:
        node.publish(msg, suffix=f"{design}/pong")

    node.subscribe(ArmCommand, on_ping, suffix=f"{design}/ping")
    node.subscribe(Skeleton, on_skeleton, suffix=f"{design}/burst")
    token = node.session.liveliness().declare_token(f"{NS}/alive/{design}")
    def stop_when_asked() -> None:
        stop.wait()
        node.stop()

    threading.Thread(target=stop_when_asked, daemon=True).start()
    node.run()
    token.undeclare()
    node.close()


def _spawn(port: int, design: str) -> subprocess.Popen[bytes]:
    args = [sys.executable, "-m", "placemate.app.bench_bus", "--serve", str(port), "--design", design]
    return subprocess.Popen(args, start_new_session=True, stdin=subprocess.DEVNULL)


def _wait_token(session: zenoh.Session, key: str, timeout: float = 20.0) -> None:
    seen = threading.Event()
    sub = session.liveliness().declare_subscriber(key, lambda s: seen.set(), history=True)
    if not seen.wait(timeout):
        raise TimeoutError(f"echo process never came up ({key})")
    sub.undeclare()


def _percentiles(samples_s: list[float]) -> tuple[float, float]:
    a = np.asarray(samples_s) * 1e6
    return float(np.percentile(a, 50)), float(np.percentile(a, 99))


class Side:
    """One way of talking to the echo process; the measuring loop is shared."""

    name = ""

    def __init__(self) -> None:
        self.got = threading.Event()
        self.done = threading.Event()
        self.arrived = 0

    def send_ping(self) -> None:
        raise NotImplementedError

    def send_burst(self, end: bool) -> None:
        raise NotImplementedError

    def round_trip(self) -> float:
        self.got.clear()
        t0 = time.perf_counter()
        self.send_ping()
        if not self.got.wait(5):
            raise TimeoutError(f"{self.name} echo did not answer")
        return time.perf_counter() - t0

    def window(self) -> int:
        self.done.clear()
        for _ in range(WINDOW):
            self.send_burst(end=False)
        self.send_burst(end=True)
        if not self.done.wait(60):
            raise TimeoutError(f"{self.name} burst did not arrive")
        return self.arrived


class RawSide(Side):
    """Raw zenoh: bytes straight into callbacks, no codec, no loop."""

    name = "raw"

    def __init__(self, session: zenoh.Session) -> None:
        super().__init__()
        self.sub = session.declare_subscriber(f"{NS}/raw/pong", self._on_pong)
        self.ping = session.declare_publisher(f"{NS}/raw/ping", express=True,
                                              congestion_control=zenoh.CongestionControl.BLOCK)
        self.burst = session.declare_publisher(f"{NS}/raw/burst",
                                               congestion_control=zenoh.CongestionControl.BLOCK)
        self.cmd = encode(ArmCommand(id=1, kind="hover", xy=(0.5, 0.5)), Header(time.time(), "bench", 0))
        self.payload = encode(skeleton(), Header(time.time(), "bench", 0))

    def _on_pong(self, s: zenoh.Sample) -> None:
        data = s.payload.to_bytes()
        if data.startswith(b"done "):
            self.arrived = int(data[5:])
            self.done.set()
        else:
            self.got.set()

    def send_ping(self) -> None:
        self.ping.put(self.cmd)

    def send_burst(self, end: bool) -> None:
        self.burst.put(b"end" if end else self.payload)

    def close(self) -> None:
        self.sub.undeclare()


class TypedSide(Side):
    """placemate's node (or another design of it): typed messages, validation, the loop thread."""

    def __init__(self, node: Any, design: str) -> None:
        super().__init__()
        self.name = design
        self.node = node
        node.subscribe(ArmCommand, self._on_pong, suffix=f"{design}/pong")
        self.loop = threading.Thread(target=node.run, daemon=True)
        self.loop.start()
        self.cmd = ArmCommand(id=1, kind="hover", xy=(0.5, 0.5))
        self.skel = skeleton()
        self.end = Skeleton(user=0, joints={}, confidence={})

    def _on_pong(self, msg: ArmCommand, header: Header) -> None:
        if msg.kind == "home":
            self.arrived = msg.id
            self.done.set()
        else:
            self.got.set()

    def send_ping(self) -> None:
        self.node.publish(self.cmd, suffix=f"{self.name}/ping")

    def send_burst(self, end: bool) -> None:
        self.node.publish(self.end if end else self.skel, suffix=f"{self.name}/burst")

    def close(self) -> None:
        self.node.stop()
        self.loop.join(timeout=2)


def measure(side: Side, rtts: list[float]) -> None:
    for i in range(WARMUP + BLOCK):
        rtt = side.round_trip()
        if i >= WARMUP:
            rtts.append(rtt)


def throughput(sides: dict[str, Side]) -> dict[str, tuple[float, int]]:
    """Each design's messages per second and messages lost, its windows interleaved with the
    others' (as the round trips are) so that load from elsewhere hits all alike."""
    took = dict.fromkeys(sides, 0.0)
    arrived = dict.fromkeys(sides, 0)
    for _ in range(BURST // WINDOW):
        for d, side in sides.items():
            t0 = time.perf_counter()
            arrived[d] += side.window()
            took[d] += time.perf_counter() - t0
    return {d: (arrived[d] / took[d], BURST - arrived[d]) for d in sides}


def bench() -> dict[str, Any]:
    port = _free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    children = [_spawn(port, d) for d in ("raw", *DESIGNS)]
    node = Node("bench", NS, BusConfig(connect=(), router_listen=(endpoint,)).as_router())
    loops = {d: make_loop(d, f"bench-{d}", BusConfig(connect=(endpoint,))) for d in DESIGNS if d != "typed"}
    try:
        for d in ("raw", *DESIGNS):
            _wait_token(node.session, f"{NS}/alive/{d}")
        print(f"bus: {ROUND_TRIPS} round trips of a small message, {BURST} skeleton-sized messages "
              f"({len(encode(skeleton(), Header(0.0, 'bench', 0)))} bytes), two processes, loopback")
        sides: dict[str, Side] = {"raw": RawSide(node.session)}
        for d in DESIGNS:
            sides[d] = TypedSide(node if d == "typed" else loops[d], d)
        rtts: dict[str, list[float]] = {d: [] for d in sides}
        # Interleaved blocks, so that load from elsewhere on the machine hits all alike.
        for _ in range(ROUND_TRIPS // BLOCK):
            for d, side in sides.items():
                measure(side, rtts[d])
        rates = throughput(sides)
        for side in sides.values():
            side.close()
        figures = {}
        for d in sides:
            p50, p99 = _percentiles(rtts[d])
            figures[d] = {"p50_us": round(p50, 1), "p99_us": round(p99, 1), "msgs_per_s": round(rates[d][0]),
                          "lost": rates[d][1]}
    finally:
        for loop in loops.values():
            loop.close()
        node.close()
        for c in children:
            os.killpg(c.pid, signal.SIGTERM)
        for c in children:
            c.wait(timeout=10)
    raw, typed = figures["raw"], figures["typed"]
    result: dict[str, Any] = {
        "p50_us": typed["p50_us"], "p99_us": typed["p99_us"],
        "raw_p50_us": raw["p50_us"], "raw_p99_us": raw["p99_us"],
        "msgs_per_s": typed["msgs_per_s"], "raw_msgs_per_s": raw["msgs_per_s"],
        "designs": figures,
    }
    print(f"  round trip p50 {typed['p50_us']:8.1f} us  (raw zenoh {raw['p50_us']:8.1f} us, "
          f"ratio {typed['p50_us'] / raw['p50_us']:.2f}x; target <= 1.5x)")
    print(f"  round trip p99 {typed['p99_us']:8.1f} us  (raw zenoh {raw['p99_us']:8.1f} us, "
          f"ratio {typed['p99_us'] / raw['p99_us']:.2f}x; target <= 3x)")
    print(f"  throughput     {typed['msgs_per_s']:8d} msg/s (raw zenoh {raw['msgs_per_s']:8d} msg/s; "
          f"delivered, decoded and validated; target >= 30000)")
    print(f"  lost in the burst: {typed['lost']} typed (dropped by the bounded ring), {raw['lost']} raw")
    print("  each design, same run:  p50 us  p99 us  msg/s  (p50 ratio to raw)")
    for d, f in figures.items():
        print(f"    {d:6s} {f['p50_us']:14.1f} {f['p99_us']:7.1f} {f['msgs_per_s']:6d}  "
              f"({f['p50_us'] / raw['p50_us']:.2f}x)")
    return {"bus": result}


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--serve", type=int, required=True)
    ap.add_argument("--design", choices=("raw", *DESIGNS), required=True)
    a = ap.parse_args()
    serve(a.serve, a.design)
