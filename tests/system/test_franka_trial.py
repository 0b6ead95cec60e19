"""The whole robot with the Franka: every process of deploy/franka-sim.toml under the
supervisor, which also runs the simulated FR3 (franky-sim, the `franka_sim` process), and
a trial with the simulated person placed within the accepted error, as for Baxter."""

from __future__ import annotations

import pytest

pytest.importorskip("franky", reason="the franka driver needs franky-control (pip install 'placemate[franka-sim]')")
pytest.importorskip("franky_sim", reason="the simulated FR3 needs franky-sim (pip install 'placemate[franka-sim]')")

from placemate.app.trials import ade_of, make_jobs, run_trials  # noqa: E402
from placemate.processes.franka_sim.main import free_loopback  # noqa: E402
from placemate.runtime.config import load_deploy  # noqa: E402
from placemate.runtime.messages import TrialEvent  # noqa: E402
from tests.support.harness import System, robot_deploy  # noqa: E402

pytestmark = pytest.mark.timeout(300)


def test_a_trial_with_the_franka_through_every_process(system: System) -> None:
    host = free_loopback()
    d = robot_deploy("franka-sim.toml", franka_sim={"hostname": host}, arm={"hostname": host})
    system.deploy.update(d)
    system.up()
    system.open()
    deploy = load_deploy(system.path)
    for name in deploy.processes:
        system.wait_alive(name, timeout=120)
    events = system.inbox(TrialEvent)
    assert system.client is not None
    (o,) = run_trials(system.client, make_jobs(deploy, ["GYR-HF"], [("simple", 1)], 3), timeout_s=150)
    assert o.placed and o.error_m <= ade_of(deploy) + 1e-9, o
    assert [e.kind for e, _ in events.items if e.trial == o.job.trial] == ["started", "placed"]
    assert o.actions and o.actions[-1].kind == "place"
