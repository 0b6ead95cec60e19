"""`placemate bench bus`: round-trip latency and throughput between two processes, for the
typed node (codec, validation, loop thread) beside raw zenoh (bytes in callbacks), both
measured in the same run over the same loopback router."""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from typing import Any

import numpy as np
import zenoh

from placemate.runtime.bus import open_session
from placemate.runtime.config import BusConfig
from placemate.runtime.messages import JOINT_NAMES, ArmCommand, Header, Skeleton, encode
from placemate.runtime.node import Node

ROUND_TRIPS = 3000
BLOCK = 300
WARMUP = 20
BURST = 20000
WINDOW = 1000  # skeletons in flight before waiting for the receiver's count
NS = "placemate/bench"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def skeleton() -> Skeleton:
    rng = np.random.default_rng(0)
    xyz = rng.random((len(JOINT_NAMES), 3))
    joints = {j: (float(p[0]), float(p[1]), float(p[2])) for j, p in zip(JOINT_NAMES, xyz, strict=True)}
    return Skeleton(user=1, joints=joints, confidence=dict.fromkeys(JOINT_NAMES, 1.0))


def serve(port: int, raw: bool) -> None:
    """The far side: echo pings, count a burst and say when all of it arrived."""
    bus = BusConfig(connect=(f"tcp/127.0.0.1:{port}",))
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    if raw:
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
    node = Node("echo", NS, bus)
    received = [0]

    def on_skeleton(msg: Skeleton, header: Header) -> None:
        if msg.user == 0:  # the end of a burst, on its own key so that it comes last
            node.publish(ArmCommand(id=received[0], kind="home", xy=None), suffix="typed/pong")
            received[0] = 0
        else:
            received[0] += 1

    def on_ping(msg: ArmCommand, header: Header) -> None:
        node.publish(msg, suffix="typed/pong")

    node.subscribe(ArmCommand, on_ping, suffix="typed/ping")
    node.subscribe(Skeleton, on_skeleton, suffix="typed/burst")
    token = node.session.liveliness().declare_token(f"{NS}/alive/typed")
    def stop_when_asked() -> None:
        stop.wait()
        node.stop()

    threading.Thread(target=stop_when_asked, daemon=True).start()
    node.run()
    token.undeclare()
    node.close()


def _spawn(port: int, raw: bool) -> subprocess.Popen[bytes]:
    args = [sys.executable, "-m", "placemate.app.bench_bus", "--serve", str(port)] + (["--raw"] if raw else [])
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
    """placemate's node: typed messages, validation, the loop thread."""

    name = "typed"

    def __init__(self, node: Node) -> None:
        super().__init__()
        self.node = node
        node.subscribe(ArmCommand, self._on_pong, suffix="typed/pong")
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
        self.node.publish(self.cmd, suffix="typed/ping")

    def send_burst(self, end: bool) -> None:
        self.node.publish(self.end if end else self.skel, suffix="typed/burst")

    def close(self) -> None:
        self.node.stop()
        self.loop.join(timeout=2)


def measure(side: Side, rtts: list[float]) -> None:
    for i in range(WARMUP + BLOCK):
        rtt = side.round_trip()
        if i >= WARMUP:
            rtts.append(rtt)


def throughput(side: Side) -> tuple[float, int]:
    t0 = time.perf_counter()
    total = sum(side.window() for _ in range(BURST // WINDOW))
    return total / (time.perf_counter() - t0), BURST - total


def bench() -> dict[str, Any]:
    port = _free_port()
    children = [_spawn(port, raw=True), _spawn(port, raw=False)]
    node = Node("bench", NS, BusConfig(connect=(), router_listen=(f"tcp/127.0.0.1:{port}",)).as_router())
    try:
        _wait_token(node.session, f"{NS}/alive/raw")
        _wait_token(node.session, f"{NS}/alive/typed")
        print(f"bus: {ROUND_TRIPS} round trips of a small message, {BURST} skeleton-sized messages "
              f"({len(encode(skeleton(), Header(0.0, 'bench', 0)))} bytes), two processes, loopback")
        raw_side, typed_side = RawSide(node.session), TypedSide(node)
        raw_rtts: list[float] = []
        typed_rtts: list[float] = []
        # Interleaved blocks, so that load from elsewhere on the machine hits both alike.
        for _ in range(ROUND_TRIPS // BLOCK):
            measure(raw_side, raw_rtts)
            measure(typed_side, typed_rtts)
        raw_rate, raw_lost = throughput(raw_side)
        typed_rate, typed_lost = throughput(typed_side)
        raw_side.close()
        typed_side.close()
        raw_p50, raw_p99 = _percentiles(raw_rtts)
        p50, p99 = _percentiles(typed_rtts)
        raw = {"p50_us": raw_p50, "p99_us": raw_p99, "msgs_per_s": raw_rate, "lost": raw_lost}
        typed = {"p50_us": p50, "p99_us": p99, "msgs_per_s": typed_rate, "lost": typed_lost}
    finally:
        node.close()
        for c in children:
            os.killpg(c.pid, signal.SIGTERM)
        for c in children:
            c.wait(timeout=10)
    result = {
        "p50_us": round(typed["p50_us"], 1), "p99_us": round(typed["p99_us"], 1),
        "raw_p50_us": round(raw["p50_us"], 1), "raw_p99_us": round(raw["p99_us"], 1),
        "msgs_per_s": round(typed["msgs_per_s"]), "raw_msgs_per_s": round(raw["msgs_per_s"]),
    }
    print(f"  round trip p50 {result['p50_us']:8.1f} us  (raw zenoh {result['raw_p50_us']:8.1f} us, "
          f"ratio {typed['p50_us'] / raw['p50_us']:.2f}x; target <= 1.5x)")
    print(f"  round trip p99 {result['p99_us']:8.1f} us  (raw zenoh {result['raw_p99_us']:8.1f} us)")
    print(f"  throughput     {result['msgs_per_s']:8d} msg/s (raw zenoh {result['raw_msgs_per_s']:8d} msg/s, "
          f"ratio {typed['msgs_per_s'] / raw['msgs_per_s']:.2f}x; delivered and decoded)")
    print(f"  lost in the burst: {typed['lost']} typed (dropped by the bounded queue), {raw['lost']} raw")
    return {"bus": result}


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--serve", type=int, required=True)
    ap.add_argument("--raw", action="store_true")
    a = ap.parse_args()
    serve(a.serve, a.raw)
