"""The robot split over two hosts (deploy/two-host.toml), and a link cut between them.

Two network namespaces joined by a veth pair stand in for the two computers: "brain"
(10.77.0.1: the router, planner, face) and "body" (10.77.0.2: tracking, speech, arm).
Each runs `placemate up FILE --host NAME`; a probe on each side (tests/two_host_probe.py)
reports what that side sees, and the brain's probe runs the trials. Needs root for
`ip netns`; skipped with the reason where that is not permitted.
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import threading
import time
import tomllib
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from tests.support import netns
from tests.support.harness import REPO, stop_groups, to_toml

BRAIN, BODY = "brain", "body"
CUT_S = 3.0
Line = dict[str, Any]


class Lines:
    """A subprocess's stdout as JSON lines, collected on a thread, waited on with deadlines."""

    def __init__(self, stream: Any, copy_to: Path) -> None:
        self.items: list[Line] = []
        self._cond = threading.Condition()
        self._copy = copy_to
        threading.Thread(target=self._read, args=(stream,), daemon=True).start()

    def _read(self, stream: Any) -> None:
        with open(self._copy, "a") as copy:
            for raw in iter(stream.readline, b""):
                copy.write(raw.decode(errors="replace"))
                copy.flush()
                try:
                    line = json.loads(raw)
                except ValueError:
                    continue
                with self._cond:
                    self.items.append(line)
                    self._cond.notify_all()

    def wait(self, pred: Callable[[Line], bool], timeout: float, what: str, start: int = 0) -> tuple[int, Line]:
        """The first line from index `start` on that satisfies `pred`, and its index."""
        deadline = time.monotonic() + timeout
        with self._cond:
            i = start
            while True:
                while i < len(self.items):
                    if pred(self.items[i]):
                        return i, self.items[i]
                    i += 1
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"{what}: nothing within {timeout:.0f} s ({len(self.items)} lines seen)")
                self._cond.wait(left)

    def snapshot(self) -> list[Line]:
        with self._cond:
            return list(self.items)

    def __len__(self) -> int:
        with self._cond:
            return len(self.items)


def alive(process: str, up: bool) -> Callable[[Line], bool]:
    return lambda line: line["kind"] == "alive" and line["process"] == process and line["up"] is up


@dataclass
class Robot:
    """Both hosts' supervisors and probes, started from one deploy file."""

    hosts: netns.HostPair
    tmp: Path
    deploy: Path
    procs: dict[str, subprocess.Popen[bytes]]
    probes: dict[str, Lines]

    def start(self, label: str, host: str, args: list[str], probe: bool = False) -> None:
        argv = self.hosts.command(host, [sys.executable, *args])
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        log = self.tmp / f"{label}.log"
        with open(log, "ab") as out_file:
            stdout: Any = subprocess.PIPE if probe else out_file
            stderr: Any = out_file
            p = subprocess.Popen(argv, stdout=stdout, stderr=stderr, stdin=subprocess.DEVNULL,
                                 cwd=REPO, env=env, start_new_session=True)
        self.procs[label] = p
        if probe:
            self.probes[host] = Lines(p.stdout, self.tmp / f"{label}.jsonl")

    def log(self, label: str) -> str:
        path = self.tmp / f"{label}.log"
        return path.read_text(errors="replace") if path.exists() else "(no log)"

    def logs(self, lines: int = 60) -> str:
        return "\n".join(f"--- {label} ---\n" + "\n".join(self.log(label).splitlines()[-lines:])
                         for label in self.procs)

    def stop(self) -> None:
        stop_groups(self.procs.values(), timeout=10)


def deploy_copy(tmp: Path, arm_time_scale: float) -> Path:
    """deploy/two-host.toml with a namespace of this run's own and the arm's speed."""
    raw = tomllib.loads((REPO / "deploy" / "two-host.toml").read_text())
    raw.setdefault("robot", {})["namespace"] = f"placemate/twohosts-{uuid.uuid4().hex[:8]}"
    raw["processes"]["arm"]["time_scale"] = arm_time_scale
    path = tmp / "two-host.toml"
    path.write_text(to_toml(raw))
    return path


@pytest.fixture
def netns_permitted() -> None:
    reason = netns.unavailable()
    if reason is not None:
        print(f"skipping the two-host tests: {reason}")
        pytest.skip(reason)


@pytest.fixture
def hosts(netns_permitted: None) -> Iterator[netns.HostPair]:
    with netns.host_pair((BRAIN, BODY)) as pair:
        yield pair


@contextlib.contextmanager
def robot(hosts: netns.HostPair, tmp: Path, arm_time_scale: float, trials: int) -> Iterator[Robot]:
    deploy = deploy_copy(tmp, arm_time_scale)
    r = Robot(hosts, tmp, deploy, {}, {})
    try:
        for host in (BRAIN, BODY):
            r.start(f"up-{host}", host, ["-m", "placemate.app.cli", "up", str(deploy), "--host", host,
                                         "--run-dir", str(tmp / f"run-{host}")])
        r.start("probe-body", BODY, ["-m", "tests.support.two_host_probe", str(deploy), "--name", "probe-body"],
                probe=True)
        r.start("probe-brain", BRAIN, ["-m", "tests.support.two_host_probe", str(deploy), "--name", "probe-brain",
                                       "--trials", str(trials)], probe=True)
        yield r
    except BaseException:
        print(r.logs())
        raise
    finally:
        r.stop()


def test_host_pair_is_wired_and_always_deleted(netns_permitted: None) -> None:
    with pytest.raises(RuntimeError, match="on purpose"), netns.host_pair(("x", "y")) as pair:
        for label, addr in zip(pair.labels, pair.addresses, strict=True):
            shown = subprocess.run(pair.command(label, ["ip", "-o", "addr", "show"]), capture_output=True,
                                   text=True, check=True).stdout
            assert f"{addr}/24" in shown, shown
        pair.set_link(False)
        state = subprocess.run(pair.command("x", ["ip", "-o", "link", "show", pair.links[0]]),
                               capture_output=True, text=True, check=True).stdout
        assert "state DOWN" in state, state
        names = pair.hosts
        raise RuntimeError("on purpose")
    listed = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True, check=True).stdout
    assert not any(name in listed for name in names), listed


def wait_all_alive(r: Robot, timeout: float = 90.0) -> None:
    """Each side sees every process of both hosts (so the link carries liveliness)."""
    names = [*tomllib.loads(r.deploy.read_text())["processes"], "supervisor-brain", "supervisor-body"]
    for host in (BRAIN, BODY):
        for name in names:
            r.probes[host].wait(alive(name, True), timeout, f"{host} sees {name} alive")


def outcome(r: Robot, trial: int, timeout: float) -> Line:
    _, line = r.probes[BRAIN].wait(lambda x: x["kind"] == "outcome" and x["trial"] == trial, timeout,
                                   f"the end of trial {trial}")
    return line


@pytest.mark.timeout(120)
def test_a_trial_completes_across_two_hosts(hosts: netns.HostPair, tmp_path: Path) -> None:
    with robot(hosts, tmp_path, arm_time_scale=10.0, trials=1) as r:
        wait_all_alive(r)
        end = outcome(r, 1, timeout=120)
        assert end["placed"], f"trial 1 did not place: {end}"
        # The body saw the planner's actions and the brain the arm's states: both crossed the link.
        assert any(x["kind"] == "action" and x["trial"] == 1 for x in r.probes[BODY].snapshot())
        assert any(x["kind"] == "arm" for x in r.probes[BRAIN].snapshot())
        print(f"two hosts: trial 1 placed after {end['steps']} steps, {end['wall_s']:.1f} s, "
              f"error {100 * end['error_m']:.1f} cm")


HOLD_MARGIN_S = 0.7  # the arm's session may notice the planner gone a little after the probe's
MAX_LEASE_S = 1.0  # a 3 s cut must outlast the lease, or nobody notices it
STALL_HINT = " (a session stalled closing its dead links: tcp/ endpoints? see docs/two-hosts.md)"


def arm_lines(lines: list[Line], t0: float, t1: float) -> list[Line]:
    return [x for x in lines if x["kind"] == "arm" and t0 <= x["t"] <= t1]


def first_after(lines: list[Line], t: float, pred: Callable[[Line], bool]) -> Line | None:
    return next((x for x in lines if x["t"] >= t and pred(x)), None)


@pytest.mark.timeout(120)
def test_a_link_cut_mid_trial(hosts: netns.HostPair, tmp_path: Path) -> None:
    from placemate.runtime.config import load_deploy

    # At 0.3 x real time the first hover takes 4-8 s: the cut and its ~1 s detection land inside it.
    with robot(hosts, tmp_path, arm_time_scale=0.3, trials=1) as r:
        lease = load_deploy(r.deploy).bus.lease
        assert lease <= MAX_LEASE_S, (
            f"bus.lease is {lease} s in deploy/two-host.toml: zenoh would not notice a {CUT_S:.0f} s cut "
            f"(set [bus] lease = {MAX_LEASE_S})")
        wait_all_alive(r)
        body, brain = r.probes[BODY], r.probes[BRAIN]
        i, _ = body.wait(lambda x: x["kind"] == "action" and x["trial"] == 1 and x["action"] == "hover",
                         60, "the planner's first hover")
        _, moving = body.wait(lambda x: x["kind"] == "arm" and x["busy"], 10, "the arm moving", start=i)
        body_start, brain_start = len(body), len(brain)
        t_cut = time.monotonic()
        hosts.set_link(False)
        try:
            _, body_gone = body.wait(alive("planner", False), 4 * lease,
                                     f"the body seeing the planner gone{STALL_HINT}", start=body_start)
            _, brain_gone = brain.wait(alive("arm", False), 4 * lease,
                                       f"the brain seeing the arm gone{STALL_HINT}", start=brain_start)
            # Not a synchronisation: the cut lasts CUT_S, whatever happens meanwhile.
            time.sleep(max(0.0, t_cut + CUT_S - time.monotonic()))
        finally:
            hosts.set_link(True)
        t_restore = time.monotonic()
        _, body_back = body.wait(alive("planner", True), 15, "the body seeing the planner back", start=body_start)
        _, brain_back = brain.wait(alive("arm", True), 15, "the brain seeing the arm back", start=brain_start)
        end = outcome(r, 1, timeout=90)
        body_lines, brain_lines = body.snapshot(), brain.snapshot()

        held = arm_lines(body_lines, body_gone["t"] + HOLD_MARGIN_S, t_restore)
        held_id = moving["last_id"]
        finished = first_after(body_lines, t_restore,
                               lambda x: x["kind"] == "arm" and not x["busy"] and x["last_id"] == held_id)
        resumed = first_after(body_lines, t_restore,
                              lambda x: x["kind"] == "arm" and bool(held) and x["joints"] != held[-1]["joints"])
        arm_seen = first_after(brain_lines, t_restore, lambda x: x["kind"] == "arm")
        # Steps decided after the cut: the planner re-announces its last action to processes
        # that come back, so "progress" is the first action of a later step.
        last_step = max((x["step"] for x in brain_lines if x["kind"] == "action" and x["t"] < t_cut), default=-1)
        next_step = first_after(brain_lines, t_restore, lambda x: x["kind"] == "action" and x["step"] > last_step)

        def since(line: Line | None, t0: float) -> float | None:
            return None if line is None else round(line["t"] - t0, 3)

        figures = {
            "cut_s": round(t_restore - t_cut, 3),
            "lease_s": lease,
            "body_sees_planner_gone_s": since(body_gone, t_cut),
            "brain_sees_arm_gone_s": since(brain_gone, t_cut),
            "body_sees_planner_back_s": since(body_back, t_restore),
            "brain_sees_arm_back_s": since(brain_back, t_restore),
            "first_arm_state_at_brain_s": since(arm_seen, t_restore),
            "arm_resumes_s": since(resumed, t_restore),
            "held_command_done_s": since(finished, t_restore),
            "next_step_decided_s": since(next_step, t_restore),
            "trial_steps": end["steps"],
            "trial_wall_s": round(end["wall_s"], 1),
        }
        (tmp_path / "link-cut.json").write_text(json.dumps(figures, indent=2))
        print("link cut figures (s after the cut / after the link returned):", json.dumps(figures))

        assert end["placed"], f"trial 1 did not place after the link returned: {end}"
        for process in ("planner", "face", "supervisor-brain"):
            assert any(alive(process, False)(x) for x in body_lines[body_start:]), f"body never saw {process} gone"
        for process in ("arm", "tracking", "supervisor-body"):
            assert any(alive(process, False)(x) for x in brain_lines[brain_start:]), f"brain never saw {process} gone"
        # The processes themselves say so in their logs (the supervisors copy them to the console).
        assert "planner gone" in r.log("up-body"), "the arm did not report the planner gone"
        assert "arm gone" in r.log("up-brain"), "the planner did not report the arm gone"
        assert held, "no arm state on the body side while the planner was gone"
        moved = max(max(abs(a - b) for a, b in zip(x["joints"], held[0]["joints"], strict=True)) for x in held)
        assert moved < 1e-6 and all(x["busy"] and x["last_id"] == held_id for x in held), (
            f"the arm did not hold its motion (command {held_id}) while the planner was gone: "
            f"joints moved up to {moved:.4f} rad; busy/last_id seen: "
            f"{sorted({(x['busy'], x['last_id']) for x in held})}")
        assert finished is not None and finished["last_ok"], f"the held command did not finish ok: {finished}"


# Bus members per host and the raw messages each sends a second: traffic in flight when a
# link is cut is what made closing a dead tcp link linger.
LOAD_RATES = {"brain-1": 100.0, "brain-2": 20.0, "brain-3": 0.0, "body-1": 100.0, "body-2": 30.0, "body-3": 5.0,
              "body-4": 0.0}
CUTS = 5
NOTICE_MARGIN_S = 1.0  # a cut is noticed within the lease plus this, by every member, every time


@pytest.mark.timeout(150)
def test_every_cut_is_noticed_within_the_lease(hosts: netns.HostPair, tmp_path: Path) -> None:
    """Five cuts in a row, with the bus settings of deploy/two-host.toml: every member on each
    host sees every member of the other host go within the lease (+1 s), and come back.
    With tcp/ endpoints some member notices up to ~11 s late in most cuts (zenoh's 10 s
    linger closing a dead tcp link), and this fails by the second cut."""
    from placemate.runtime.config import load_deploy

    deploy = deploy_copy(tmp_path, arm_time_scale=1.0)
    lease = load_deploy(deploy).bus.lease
    members = {"router": BRAIN, **{n: BRAIN if n.startswith(BRAIN) else BODY for n in LOAD_RATES}}
    procs: dict[str, subprocess.Popen[bytes]] = {}
    lines: dict[str, Lines] = {}
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}

    def wait_pairs(pairs: list[tuple[str, str]], up: bool, starts: dict[str, int],
                   deadline: float) -> dict[tuple[str, str], float | None]:
        """When `me` saw `other` come up (or go), for each pair; None if not by the deadline."""
        seen: dict[tuple[str, str], float | None] = {}
        for me, other in pairs:
            try:
                _, line = lines[me].wait(alive(other, up), max(0.0, deadline - time.monotonic()),
                                         f"{me} seeing {other} {'up' if up else 'gone'}", start=starts.get(me, 0))
                seen[(me, other)] = line["t"]
            except TimeoutError:
                seen[(me, other)] = None
        return seen

    try:
        for name, host in members.items():
            rate = str(LOAD_RATES.get(name, 0.0))
            argv = [sys.executable, "-m", "tests.support.link_cut_peer", str(deploy), name, rate]
            with open(tmp_path / f"{name}.log", "ab") as log:
                procs[name] = subprocess.Popen(hosts.command(host, argv + (["--router"] if name == "router" else [])),
                                               stdout=subprocess.PIPE, stderr=log, stdin=subprocess.DEVNULL,
                                               cwd=REPO, env=env, start_new_session=True)
            lines[name] = Lines(procs[name].stdout, tmp_path / f"{name}.jsonl")
        every_pair = [(me, other) for me in members for other in members if me != other]
        cross = [(me, other) for me, other in every_pair if members[me] != members[other]]
        missing = [p for p, t in wait_pairs(every_pair, True, {}, time.monotonic() + 60).items() if t is None]
        assert not missing, f"never saw each other (watcher, member): {missing}"
        notice: list[float] = []
        back: list[float] = []
        for cut in range(1, CUTS + 1):
            starts = {name: len(lines[name]) for name in members}
            t_cut = time.monotonic()
            hosts.set_link(False)
            try:
                gone = wait_pairs(cross, False, starts, t_cut + lease + NOTICE_MARGIN_S)
            finally:
                hosts.set_link(True)
            t_restore = time.monotonic()
            late = sorted(p for p, t in gone.items() if t is None)
            assert not late, (
                f"cut {cut}: not noticed within {lease + NOTICE_MARGIN_S:.1f} s by (watcher, member) {late}; "
                f"are the endpoints of deploy/two-host.toml tcp/? (zenoh lingers 10 s closing a dead tcp link; "
                f"see docs/two-hosts.md)")
            notice += [t - t_cut for t in gone.values() if t is not None]
            returned = wait_pairs(cross, True, starts, t_restore + 15)
            absent = sorted(p for p, t in returned.items() if t is None)
            assert not absent, f"cut {cut}: not back within 15 s of the link returning: {absent}"
            back += [t - t_restore for t in returned.values() if t is not None]
        print(f"{CUTS} cuts, {len(cross)} watcher/member pairs across the link: noticed after "
              f"{min(notice):.2f}-{max(notice):.2f} s (lease {lease} s), back {min(back):.2f}-{max(back):.2f} s "
              f"after the link returned")
    finally:
        stop_groups(procs.values(), timeout=10)
