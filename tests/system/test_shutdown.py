"""Shutdown under abuse: the supervisor killed with SIGKILL mid-trial, again and again,
leaves no process behind; storms of SIGTERM stop each process, and the supervisor, cleanly
(exit 0) instead of deadlocking in a signal handler."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path
from typing import Any

import pytest

from placemate.app.trials import SYSTEM_PROCESSES, make_jobs
from placemate.runtime.config import load_deploy
from placemate.runtime.messages import TrialControl, TrialEvent
from placemate.runtime.supervisor import query_status
from tests.support.harness import System, robot_deploy

pytestmark = pytest.mark.timeout(300)
KILLS = 20
GONE_WITHIN_S = 10.0  # a generous wait; the guarantee (2 s) is the Shutdown deadline's
STORM = 50


def gone(pid: int) -> bool:
    """Exited (a zombie waiting for its reaper counts as gone: it runs no code)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return True
    return state in ("Z", "X")


def wait_gone(pids: dict[str, int], timeout: float = GONE_WITHIN_S) -> dict[str, float]:
    """Seconds until each process is gone; a survivor past `timeout` fails the test."""
    start = time.monotonic()
    left = dict(pids)
    took: dict[str, float] = {}
    while left:
        for name, pid in list(left.items()):
            if gone(pid):
                took[name] = time.monotonic() - start
                del left[name]
        if left and time.monotonic() - start > timeout:
            for pid in left.values():
                os.kill(pid, signal.SIGKILL)
            raise AssertionError(f"still running {timeout} s after: {left}")
        time.sleep(0.02)  # polling /proc: there is no event for another process's exit
    return took


def robot(tmp: Path, cache: Path) -> tuple[System, Any]:
    """The robot without its face, the arm on its file driver with a clearance map cache
    shared between runs (so each start is quick)."""
    tmp.mkdir(exist_ok=True)
    s = System(tmp, robot_deploy(arm={"driver": "file", "time_scale": 50.0, "cache_dir": str(cache)}))
    del s.deploy["processes"]["face"]
    s.up()
    s.open()
    for name in SYSTEM_PROCESSES:
        s.wait_alive(name, timeout=90)
    return s, load_deploy(s.path)


def pids(s: System) -> dict[str, int]:
    assert s.node is not None
    st = query_status(s.node)
    assert st is not None, "the supervisor did not answer"
    return {n: v["pid"] for n, v in st.items() if v["pid"]}


def test_a_killed_supervisor_leaves_no_process_mid_trial(tmp_path: Path) -> None:
    worst = 0.0
    for i in range(KILLS):
        s, deploy = robot(tmp_path / f"run{i}", tmp_path / "cache")
        try:
            children = pids(s)
            assert sorted(children) == sorted(SYSTEM_PROCESSES)
            (job,) = make_jobs(deploy, ["GYR-HF"], [("simple", 1)], seed=i)
            events = s.inbox(TrialEvent)
            s.publish(TrialControl(cmd="start", trial=job.trial, config=job.config, task=job.task,
                                   scenario=job.scenario))
            events.get(lambda e: e.kind == "started", timeout=30)
            s.procs["supervisor"].kill()
            took = wait_gone(children)
            worst = max(worst, *took.values())
        finally:
            s.close()
    print(f"{KILLS} kills: the last child gone at most {worst:.2f} s after the supervisor")


def storm(pid: int) -> None:
    for _ in range(STORM):
        try:
            os.kill(pid, signal.SIGTERM)
        except ProcessLookupError:
            return


def test_sigterm_storms_stop_every_process_cleanly(tmp_path: Path) -> None:
    s, _ = robot(tmp_path / "run", tmp_path / "cache")
    try:
        children = pids(s)
        for name, pid in children.items():
            storm(pid)
            wait_gone({name: pid})
        assert s.node is not None
        deadline = time.monotonic() + 20
        while True:  # the supervisor sees each exit at its next poll
            st = query_status(s.node)
            assert st is not None
            if all(st[n]["state"] == "exited" for n in children) or time.monotonic() > deadline:
                break
        assert {n: (st[n]["state"], st[n]["last_exit"]) for n in children} == \
            {n: ("exited", 0) for n in children}, st
        sup = s.procs["supervisor"]
        storm(sup.pid)
        assert sup.wait(timeout=20) == 0
    finally:
        s.close()
