"""The robot driven by an outside client (`tests/support/wire_client.py`) that knows only
docs/messages.md and imports only zenoh, msgpack and the standard library: the robot of
deploy/sim.toml under the supervisor, the client in place of the tracking and speech
processes (the person), under its own name added to the planner's sources as the doc says.
It places at a reachable goal, says it cannot reach an unreachable one and places at the
nearest reachable cell after a yes, and aborts on a stop."""

from __future__ import annotations

import ast
import math
import sys
from typing import Any

import pytest

from tests.support.harness import REPO, System, robot_deploy
from tests.support.wire_client import RobotClient, play_trial

pytestmark = pytest.mark.timeout(240)

NAME = "client"


def test_the_client_imports_only_zenoh_msgpack_and_the_standard_library() -> None:
    tree = ast.parse((REPO / "tests" / "support" / "wire_client.py").read_text())
    modules = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    modules |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    assert modules - set(sys.stdlib_module_names) == {"zenoh", "msgpack"}, modules


@pytest.fixture
def robot(system: System) -> Any:
    deploy = robot_deploy(planner={"step_period": 0.4, "pointing_sources": ["tracking", NAME],
                                   "speech_sources": ["speech", NAME]})
    for person_side in ("tracking", "speech"):  # the client is the person
        del deploy["processes"][person_side]
    system.deploy.update(deploy)
    system.up()
    system.open()
    for name in ("planner", "arm", "face"):
        system.wait_alive(name, timeout=90)
    client = RobotClient(system.deploy["bus"]["connect"][0], system.ns, NAME)
    try:
        assert client.sees("planner")
        yield client
    finally:
        client.close()


def test_an_outside_client_drives_trials_from_the_wire_doc(robot: RobotClient, system: System) -> None:
    grid = robot.grid()
    ade = 0.5 * math.hypot(grid.dx, grid.dy)
    reachable = [c for c in grid.cells() if grid.can_reach(c)]
    assert reachable and len(reachable) < len(grid.cells())  # the arm does not reach the whole table

    # A goal the arm reaches: the person points a little off its centre and says yes there.
    goal = reachable[len(reachable) // 2]
    gx, gy = grid.centre(goal)
    end, actions = play_trial(robot, 1, "GY", (gx + 0.02, gy - 0.01), lambda a: a["cell"] == list(goal),
                              timeout=90)
    assert (end["kind"], end["reason"]) == ("placed", "goal"), (end, actions, system.log_tail("supervisor"))
    assert math.dist(end["xy"], (gx, gy)) <= ade
    assert [a["step"] for a in actions] == list(range(len(actions))) and end["step"] == len(actions)

    # A goal out of reach: the robot says so; the person takes the nearest cell it reaches.
    far = (grid.gx * 2 // 3, grid.gy // 2)  # two thirds of the way to the person, mid-table
    assert not grid.can_reach(far)
    nearest = grid.nearest_reachable(far)
    fx, fy = grid.centre(far)
    end, actions = play_trial(robot, 2, "GY", (fx + 0.02, fy - 0.01),
                              lambda a: a.get("unreachable") == list(far), timeout=90)
    offers = [a for a in actions if a.get("unreachable") is not None]
    assert offers, (actions, system.log_tail("supervisor"))
    assert offers[0]["say"] == "I can't reach there; the nearest I can reach is here."
    assert offers[0]["cell"] == list(nearest) and offers[0]["xy"] == pytest.approx(grid.centre(nearest))
    assert (end["kind"], end["reason"]) == ("placed", "nearest_reachable"), (end, actions)
    assert end["step"] <= 15
    assert math.dist(end["xy"], grid.centre(nearest)) <= ade

    # A stop ends the running trial, aborted, with its reason.
    events = robot.watch("trial/event")
    robot.put("trial/control", {"cmd": "start", "trial": 3, "config": "GYR", "task": "simple"})
    assert events.get(timeout=30)["kind"] == "started"
    robot.put("trial/control", {"cmd": "stop", "trial": 3, "config": "GYR", "task": "simple"})
    end = events.get(timeout=30)
    assert (end["trial"], end["kind"], end["reason"]) == (3, "aborted", "stop")
    assert robot.ask("stats/planner")["rejected_total"] == 0

