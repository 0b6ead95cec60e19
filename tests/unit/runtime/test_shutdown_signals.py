"""A process frozen (SIGSTOP) longer than the shutdown watch's period and continued is not
stopped: only SIGTERM and SIGINT stop it. (CPython's sigtimedwait, interrupted after its
timeout passed, returns a siginfo it never filled in; taken as a signal, it once stopped
the Franka simulator a test had frozen to cut the arm's link.)"""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest

pytestmark = pytest.mark.timeout(60)

CHILD = """
import sys, threading
from placemate.runtime import process
process.WATCH_PERIOD_S = 0.1
process.block_stop_signals()
done = threading.Event()
shutdown = process.Shutdown(done.set)
print("ready", flush=True)
for line in sys.stdin:  # each line asks: stopped yet, and why
    stopped = done.is_set()  # before the reason is read: the reason is set first, so a
    print(repr(shutdown.reason), flush=True)  # stopped child always answers 'SIGTERM'
    if stopped:
        break
"""


def test_a_frozen_and_continued_process_goes_on_and_stops_on_sigterm() -> None:
    p = subprocess.Popen([sys.executable, "-c", CHILD], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                         text=True, start_new_session=True)
    try:
        assert p.stdout is not None and p.stdin is not None
        assert p.stdout.readline().strip() == "ready"
        for _ in range(3):
            p.send_signal(signal.SIGSTOP)
            time.sleep(0.5)  # frozen for five watch periods: the condition under test
            p.send_signal(signal.SIGCONT)
            p.stdin.write("?\n")
            p.stdin.flush()
            assert p.stdout.readline().strip() == "''"  # not stopping
        p.send_signal(signal.SIGTERM)
        reason = ""
        while reason != "'SIGTERM'":
            p.stdin.write("?\n")
            p.stdin.flush()
            reason = p.stdout.readline().strip()
            assert reason in ("''", "'SIGTERM'"), reason
    finally:
        p.kill()
        p.wait(timeout=10)
