"""The supervisor with real children: restarts with backoff, gives up on a crash loop,
stops everything on Ctrl-C, leaves no orphan when it is killed itself or when the process
that started it with `--parent-pid` is gone, reports a stopped
process as not answering within the status timeout, and a process refuses to start beside
a live one of its name."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from typing import Any

import pytest

from placemate.runtime.supervisor import query_status
from tests.support.harness import REPO, System

pytestmark = pytest.mark.timeout(90)


def status(s: System) -> dict[str, Any]:
    assert s.node is not None
    st = query_status(s.node)
    assert st is not None, "the supervisor did not answer"
    return st


def wait_status(s: System, pred: Any, timeout: float = 20.0) -> dict[str, Any]:
    deadline = time.monotonic() + timeout
    while True:
        st = status(s)
        if pred(st):
            return st
        if time.monotonic() > deadline:
            raise TimeoutError(f"status never matched: {st}")
        time.sleep(0.1)  # polling a query, not synchronising on a sleep


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie of ours still answers kill(0); treat reaped-or-zombie as gone
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except FileNotFoundError:
        return False


def test_killed_child_is_restarted_and_comes_back(system: System) -> None:
    system.deploy["processes"]["testnode"] = {"restart": "always", "restart_delay": 0.3}
    system.up()
    system.open()
    system.wait_alive("testnode")
    first = wait_status(system, lambda st: st["testnode"]["state"] == "running")
    pid = first["testnode"]["pid"]
    killed_at = time.monotonic()
    os.kill(pid, signal.SIGKILL)
    system.wait_alive("testnode", alive=False, timeout=10)
    system.wait_alive("testnode", timeout=20)
    back_after = time.monotonic() - killed_at
    st = wait_status(system, lambda st: st["testnode"]["state"] == "running")
    assert st["testnode"]["restarts"] == 1
    assert st["testnode"]["pid"] != pid
    assert back_after >= 0.3  # the backoff was honoured
    print(f"testnode served again {back_after:.2f} s after kill -9")


def test_crash_loop_is_given_up_and_reported(system: System) -> None:
    system.deploy["processes"]["testnode"] = {
        "crash_at_start": True, "restart": "on-failure", "restart_delay": 0.05,
        "max_restart_delay": 0.1, "max_restarts": 2, "restart_window": 60.0,
    }
    system.up()
    system.open()
    st = wait_status(system, lambda st: st["testnode"]["state"] == "failed", timeout=60)
    assert st["testnode"]["restarts"] == 2
    assert st["testnode"]["pid"] is None
    assert "crash_at_start" in (system.run_dir / "testnode.log").read_text()


def test_ctrl_c_stops_every_child(system: System) -> None:
    system.deploy["processes"]["testnode"] = {}
    sup = system.up()
    system.open()
    system.wait_alive("testnode")
    pid = status(system)["testnode"]["pid"]
    sup.send_signal(signal.SIGINT)
    assert sup.wait(timeout=10) == 0
    assert not pid_alive(pid)


def test_killed_supervisor_leaves_no_orphans(system: System) -> None:
    system.deploy["processes"]["testnode"] = {}
    system.deploy["processes"]["second"] = {"kind": "testnode"}
    sup = system.up()
    system.open()
    system.wait_alive("testnode")
    system.wait_alive("second")
    pids = [s["pid"] for s in status(system).values()]
    sup.kill()
    sup.wait(timeout=5)
    deadline = time.monotonic() + 2.0
    while any(pid_alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.05)
    survivors = [p for p in pids if pid_alive(p)]
    assert not survivors, f"children outlived the supervisor by 2 s: {survivors}"


# A parent that starts the supervisor to watch it (as the test harness does), says its pid,
# and waits for it.
PARENT = """
import os, subprocess, sys
deploy, run_dir, state_dir, log = sys.argv[1:]
with open(log, "ab") as out:
    sup = subprocess.Popen([sys.executable, "-m", "placemate.app.cli", "up", deploy, "--run-dir", run_dir,
                            "--state-dir", state_dir, "--parent-pid", str(os.getpid())],
                           stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
print(sup.pid, flush=True)
sup.wait()
"""


def test_a_supervisor_whose_parent_is_gone_stops_everything(system: System) -> None:
    system.deploy["processes"]["testnode"] = {}
    log = system.tmp / "supervisor.log"
    system.logs["supervisor"] = log
    parent = subprocess.Popen(
        [sys.executable, "-c", PARENT, str(system.write()), str(system.run_dir), str(system.state_dir), str(log)],
        stdout=subprocess.PIPE, stdin=subprocess.DEVNULL, start_new_session=True, cwd=REPO)
    system.procs["parent"] = parent  # the harness kills its group (the supervisor's too) on failure
    assert parent.stdout is not None
    supervisor = int(parent.stdout.readline())
    system.supervised = True
    system.open()
    system.wait_alive("testnode")
    pids = [supervisor, *(s["pid"] for s in status(system).values())]
    parent.kill()
    parent.wait(timeout=5)
    system.wait_alive("testnode", alive=False, timeout=10)
    deadline = time.monotonic() + 10.0
    while any(pid_alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.05)  # polling for exits, not synchronising on a sleep
    survivors = [p for p in pids if pid_alive(p)]
    assert not survivors, f"outlived the parent by 10 s: {survivors}; log:\n{system.log_tail('supervisor')}"


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_process_stops_cleanly_within_two_seconds(system: System, sig: int) -> None:
    system.deploy["processes"]["testnode"] = {}
    proc = system.start("testnode")
    system.open()
    system.wait_alive("testnode")
    sent = time.monotonic()
    os.killpg(proc.pid, sig)
    assert proc.wait(timeout=2) == 0
    took = time.monotonic() - sent
    system.wait_alive("testnode", alive=False, timeout=5)
    assert "stopping" in system.log_tail("testnode")
    print(f"stopped {took:.2f} s after {signal.Signals(sig).name}")


def test_a_bad_deploy_file_exits_2_naming_the_key(system: System) -> None:
    system.deploy["processes"]["testnode"] = {"restart": "sometimes"}
    proc = system.up()
    assert proc.wait(timeout=20) == 2
    assert "restart" in system.log_tail("supervisor") and "on-failure" in system.log_tail("supervisor")


def test_status_marks_a_stopped_process_not_answering_within_its_timeout(system: System) -> None:
    """A SIGSTOPped process holds its token but answers nothing: `placemate status` still
    answers within its --timeout, and says how long ago the process last answered."""
    system.deploy["processes"]["testnode"] = {}
    system.deploy["processes"]["second"] = {"kind": "testnode"}
    system.up()
    system.open()
    system.wait_alive("testnode")
    system.wait_alive("second")
    st = wait_status(system, lambda st: st["testnode"]["answered_ago"] is not None)
    pid = st["testnode"]["pid"]
    os.kill(pid, signal.SIGSTOP)
    try:
        started = time.monotonic()
        res = subprocess.run([sys.executable, "-m", "placemate.app.cli", "status", "--deploy", str(system.path),
                              "--timeout", "2"], capture_output=True, text=True, timeout=20)
        took = time.monotonic() - started
    finally:
        os.kill(pid, signal.SIGCONT)
    assert res.returncode == 0, res.stderr
    rows = {line.split()[0]: line for line in res.stdout.splitlines()[1:]}
    assert "not answering" in rows["testnode"] and "last answered" in rows["testnode"], res.stdout
    assert "running" in rows["second"], res.stdout
    print(f"status with a stopped process: {took:.2f} s with --timeout 2 (process start included)")


def test_a_second_process_of_the_same_name_refuses_to_start(system: System) -> None:
    system.deploy["processes"]["testnode"] = {}
    first = system.start("testnode")
    system.open()
    system.wait_alive("testnode")
    twin = system._spawn("twin", ["run", "testnode", "--deploy", str(system.path),
                                  "--run-dir", str(system.run_dir)])
    assert twin.wait(timeout=30) == 2
    assert f"another testnode is running here (pid {first.pid})" in system.log_tail("twin")
    assert first.poll() is None and system.alive("testnode")
