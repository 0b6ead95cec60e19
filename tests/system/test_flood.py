"""Oversized payloads: the whole robot under the supervisor while another process puts a
10 MB payload on every key of the wire contract ten times a second for 30 s. Every
receiver rejects them on their byte length, before copying or unpacking them, so the arm
keeps publishing its state at its rate and its memory stays near its quiet size."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from placemate.runtime.messages import BY_KEY, ArmState
from placemate.runtime.supervisor import query_status
from tests.support.harness import REPO, System, robot_deploy, stop_groups

pytestmark = pytest.mark.timeout(300)

PAYLOAD_BYTES = 10 * 1024 * 1024
FLOOD_S = 30.0
FLOOD_HZ = 10.0  # payloads per second on each key
QUIET_S = 5.0
MIN_STATE_HZ = 18.0  # the arm publishes at 20 Hz
MAX_RSS_GROWTH = 1.5

# The flooder: a plain zenoh session, a valid msgpack map with a 10 MB blob (what would be
# unpacked whole if the size were checked after parsing), on every key, FLOOD_HZ times a
# second each; prints how many it put.
FLOODER = """
import json, sys, time
import msgpack, zenoh
from placemate.runtime.bus import open_session
from placemate.runtime.config import BusConfig

ns, endpoint, size, seconds, hz, keys = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4]), \\
    float(sys.argv[5]), sys.argv[6:]
payload = zenoh.ZBytes(msgpack.packb({"v": 1, "stamp": time.time(), "src": "flood", "seq": 0, "id": 1,
                                     "blob": bytes(size)}))  # made once: a put then copies nothing
session = open_session(BusConfig(connect=(endpoint,)))
pubs = [session.declare_publisher(f"{ns}/{k}", congestion_control=zenoh.CongestionControl.BLOCK) for k in keys]
put, start = 0, time.monotonic()
while time.monotonic() - start < seconds:
    for p in pubs:
        p.put(payload)
        put += 1
    behind = start + put / len(pubs) / hz - time.monotonic()
    if behind > 0:
        time.sleep(behind)  # pacing the flood, not waiting for anything
print(json.dumps({"put": put, "seconds": time.monotonic() - start}), flush=True)
session.close()
"""


def rss_bytes(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    raise AssertionError(f"no VmRSS for pid {pid}")


def state_rate(stamps: list[float], t0: float, t1: float) -> tuple[float, float]:
    """Messages per second with stamps in [t0, t1], and the longest gap between them (s)."""
    inside = sorted(s for s in stamps if t0 <= s <= t1)
    gaps = [b - a for a, b in zip(inside, inside[1:], strict=False)]
    return len(inside) / (t1 - t0), max(gaps, default=t1 - t0)


def test_the_arm_keeps_its_rate_and_memory_under_10_mb_payloads_on_every_key(system: System) -> None:
    system.deploy.update(robot_deploy())
    system.up()
    system.open()
    for name in system.deploy["processes"]:
        system.wait_alive(name, timeout=90)
    assert system.node is not None
    states = system.inbox(ArmState)
    status = query_status(system.node)
    assert status is not None, "the supervisor did not answer"
    arm_pid = status["arm"]["pid"]

    def arm_stamps() -> list[float]:
        return [h.stamp for _, h in list(states.items) if h.src == "arm"]

    states.get(timeout=30)
    quiet_start = time.time()
    quiet_rss = [rss_bytes(arm_pid)]
    done = threading.Event()
    done.wait(QUIET_S)  # measuring the quiet rate over this window
    quiet_rss.append(rss_bytes(arm_pid))
    quiet_hz, _ = state_rate(arm_stamps(), quiet_start, time.time())

    endpoint = system.deploy["bus"]["connect"][0]
    keys = sorted(BY_KEY)
    flooder = subprocess.Popen(
        [sys.executable, "-c", FLOODER, system.ns, endpoint, str(PAYLOAD_BYTES), str(FLOOD_S), str(FLOOD_HZ), *keys],
        cwd=REPO, stdout=subprocess.PIPE, start_new_session=True)
    try:
        flood_start = time.time()
        flood_rss: list[int] = []
        while flooder.poll() is None:  # sampling the arm's memory once a second until the flood ends
            flood_rss.append(rss_bytes(arm_pid))
            done.wait(1.0)
        flood_end = time.time()
        assert flooder.returncode == 0
        assert flooder.stdout is not None
        report = json.loads(flooder.stdout.read().decode().strip().splitlines()[-1])
    finally:
        stop_groups([flooder], timeout=5)
    flood_hz, longest_gap = state_rate(arm_stamps(), flood_start + 1.0, flood_end)
    after = query_status(system.node)
    assert after is not None
    offered = report["put"] / report["seconds"] / len(keys)
    print(f"flood: {report['put']} payloads of {PAYLOAD_BYTES >> 20} MB in {report['seconds']:.1f} s "
          f"({offered:.1f}/s on each of {len(keys)} keys)")
    print(f"arm state: quiet {quiet_hz:.1f} Hz, flooded {flood_hz:.1f} Hz (longest gap {1000 * longest_gap:.0f} ms)")
    print(f"arm RSS: quiet {max(quiet_rss) >> 20} MB, flooded max {max(flood_rss) >> 20} MB; "
          f"arm rejected {after['arm'].get('rejected_total')}")
    assert after["arm"]["state"] == "running" and after["arm"]["restarts"] == 0, after["arm"]
    assert after["arm"]["rejected_total"] > 0, "the arm counted no oversized payload"
    assert flood_hz >= MIN_STATE_HZ, f"arm state {flood_hz:.1f} Hz under the flood (quiet {quiet_hz:.1f} Hz)"
    assert max(flood_rss) < MAX_RSS_GROWTH * max(quiet_rss), (
        f"arm RSS {max(flood_rss) >> 20} MB under the flood, quiet {max(quiet_rss) >> 20} MB")
