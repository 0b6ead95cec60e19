"""`placemate arm recover` (the real CLI, over the bus) against an arm with nothing to
recover: the file and pybullet drivers answer the request with no fault and say so in the
log; a request while a motion runs is answered at once and the motion goes on; a
`placemate pub arm/recover` request is answered the same way, once per id; a bad deploy
file or timeout and a bus without an arm are clear errors."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from placemate.runtime.messages import ArmCommand, ArmRecover
from tests.integration.test_arm_process import GRID, start_arm
from tests.support.harness import REPO, System

pytestmark = pytest.mark.timeout(120)


def placemate(system: System, *args: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "placemate.app.cli", *args, "--deploy", str(system.path)],
                          cwd=REPO, capture_output=True, text=True, timeout=timeout, start_new_session=True)


@pytest.mark.parametrize("driver", ["file", "pybullet"])
def test_an_arm_without_faults_answers_that_there_is_nothing_to_recover(
        system: System, tmp_path: Path, driver: str) -> None:
    states = start_arm(system, tmp_path, f"processes.arm.driver={driver}")
    res = placemate(system, "arm", "recover")
    assert res.returncode == 0, res.stderr + res.stdout
    assert "nothing to recover" in res.stdout
    answered = [s for s in states.messages() if s.recover_id is not None]
    assert answered and all(s.fault is None for s in states.messages())
    assert "nothing to recover" in system.log_tail("arm", 200)

    # While a motion runs, a request is answered at once: no fault, and the motion goes on.
    mark = len(states)
    system.publish(ArmCommand(1, "hover", GRID.center((2, 8))))
    states.get(lambda s: s.busy and s.last_id == 1, start=mark)
    system.publish(ArmRecover(7))
    during = states.get(lambda s: s.recover_id == 7, start=mark)
    assert during.fault is None
    done = states.get(lambda s: not s.busy and s.last_id == 1, timeout=60, start=mark)
    assert done.last_ok, done.error

    # `placemate pub` works too; a resend of the id answered last changes nothing.
    res = placemate(system, "pub", "arm/recover", '{"id": 8}')
    assert res.returncode == 0, res.stderr
    states.get(lambda s: s.recover_id == 8, start=mark)
    system.publish(ArmRecover(8))
    system.publish(ArmCommand(2, "home", None))  # a barrier: answered after the resend
    states.get(lambda s: s.last_id == 2 and not s.busy, timeout=60, start=mark)
    assert system.log_tail("arm", 400).count("recovery 8:") == 1


def test_bad_arguments_and_no_arm_are_clear_errors(system: System) -> None:
    bad = subprocess.run([sys.executable, "-m", "placemate.app.cli", "arm", "recover", "--deploy", "/nonexistent.toml"],
                         cwd=REPO, capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "/nonexistent.toml not found" in bad.stderr, bad.stderr
    res = placemate(system, "arm", "recover", "--timeout", "0")
    assert res.returncode == 2 and "--timeout must be > 0" in res.stderr, res.stderr
    system.write()
    system.open()  # a router, but no arm on it
    res = placemate(system, "arm", "recover", "--timeout", "2")
    assert res.returncode == 1 and "no arm state" in res.stderr, res.stderr
