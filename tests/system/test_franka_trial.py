"""The whole robot with the Franka: every process of deploy/franka-sim.toml under the
supervisor, which also runs the simulated FR3 (franky-sim, the `franka_sim` process), and
a trial with the simulated person placed within the accepted error, as for Baxter. Then
the simulator killed mid-trial: the supervisor restarts it, the arm reports the fault and
refuses every motion, the planner aborts the trial (`arm_fault`), and after `placemate arm recover`
the next trial places again."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import threading

import pytest

pytest.importorskip("franky", reason="the franka driver needs franky-control (pip install 'placemate[franka-sim]')")
pytest.importorskip("franky_sim", reason="the simulated FR3 needs franky-sim (pip install 'placemate[franka-sim]')")

from placemate.app.trials import ade_of, make_jobs, run_trials  # noqa: E402
from placemate.processes.franka_sim.main import free_loopback  # noqa: E402
from placemate.runtime.config import load_deploy  # noqa: E402
from placemate.runtime.messages import Action, ArmState, TrialEvent  # noqa: E402
from placemate.runtime.supervisor import query_status  # noqa: E402
from tests.support.harness import REPO, System, robot_deploy  # noqa: E402

pytestmark = pytest.mark.timeout(300)


@pytest.mark.timeout(600)
def test_a_trial_with_the_franka_through_every_process_and_a_fault_recovered(system: System) -> None:
    host = free_loopback()
    d = robot_deploy("franka-sim.toml", franka_sim={"hostname": host}, arm={"hostname": host})
    system.deploy.update(d)
    system.up()
    system.open()
    deploy = load_deploy(system.path)
    for name in deploy.processes:
        system.wait_alive(name, timeout=120)
    events = system.inbox(TrialEvent)
    assert system.client is not None and system.node is not None
    (o,) = run_trials(system.client, make_jobs(deploy, ["GYR-HF"], [("simple", 1)], 3), timeout_s=150)
    assert o.placed and o.error_m <= ade_of(deploy) + 1e-9, o
    assert [e.kind for e, _ in events.items if e.trial == o.job.trial] == ["started", "placed"]
    assert o.actions and o.actions[-1].kind == "place"

    # The simulator dies while the arm hovers: the supervisor starts it again, but the arm's
    # fault latches, and the planner aborts the trial on the first state that reports it.
    states = system.client.inbox(ArmState, sources=("arm",))
    actions = system.client.inbox(Action, sources=("planner",))
    aborted, fixed = make_jobs(deploy, ["GYR-HF"], [("simple", 2)], 5, first_trial=2)
    first = []
    runner = threading.Thread(target=lambda: first.extend(run_trials(system.client, [aborted], timeout_s=240)))
    runner.start()
    actions.get(lambda a: a.trial == aborted.trial and a.kind in ("hover", "place"), timeout=120)
    mark = len(states)
    start = states.get(lambda s: s.busy, timeout=30, start=mark)
    states.get(lambda s: s.busy and math.dist(s.ee, start.ee) > 0.01, timeout=30, start=mark)
    status = query_status(system.node, timeout=5.0)
    assert status is not None
    os.killpg(status["franka_sim"]["pid"], signal.SIGKILL)
    runner.join(timeout=300)
    assert not runner.is_alive() and first, "the trial did not end"
    assert not first[0].placed and first[0].event is not None and first[0].event.kind == "aborted", first[0]
    assert first[0].event.reason == "arm_fault", first[0].event
    faulted = states.messages()[-1]
    assert faulted.fault is not None, faulted
    system.wait_alive("franka_sim", timeout=60)  # restarted by the supervisor

    # The operator recovers the arm; the next trial places again.
    res = subprocess.run([sys.executable, "-m", "placemate.app.cli", "arm", "recover", "--deploy", str(system.path)],
                         cwd=REPO, capture_output=True, text=True, timeout=150, start_new_session=True)
    assert res.returncode == 0 and "recovered" in res.stdout, res.stdout + res.stderr
    (o,) = run_trials(system.client, [fixed], timeout_s=150)
    assert o.placed and o.error_m <= ade_of(deploy) + 1e-9, o
