"""The tracking process on a real bus: the file driver replaying a real recording, the sim
driver acting out the simulated person, and a missing recording at start-up."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from placemate.drivers.sim.person import PersonParams
from placemate.runtime.messages import Action, Goal, Pointing, Scenario, Skeleton, TrialControl
from tests.support.harness import System

pytestmark = pytest.mark.timeout(60)

GES05 = Path(__file__).resolve().parents[1] / "data" / "skeleton" / "ms_laban_Ges05_demopoint.csv"
TABLE = (1.135, 1.88)
GRID = (9, 15)


def centre(ix: int, iy: int) -> tuple[float, float]:
    return ((ix + 0.5) * TABLE[0] / GRID[0], (iy + 0.5) * TABLE[1] / GRID[1])


def test_file_driver_replays_ges05_with_skeletons_and_no_table_target(system: System) -> None:
    system.deploy["processes"]["tracking"] = {"driver": "file", "path": str(GES05), "speed": 4.0, "loop": True}
    system.start("tracking")
    system.open()
    skeletons = system.inbox(Skeleton)
    pointings = system.inbox(Pointing)
    system.wait_alive("tracking")
    # Two passes of the 190-frame recording: the whole gesture goes by at least once.
    skeletons.get(lambda m: True, timeout=20, start=2 * 190)
    assert len(pointings) == 0
    sk = skeletons.items[-1][0]
    assert sk.user == 1 and len(sk.joints) == 15 and all(0 <= c <= 1 for c in sk.confidence.values())
    raised = [m for m, _ in skeletons.items if m.joints["right_hand"][2] > m.joints["head"][2]]
    assert raised, "the recording's raised right hand should be among the replayed frames"
    assert system.stats("tracking")["rejected_total"] == 0


def test_sim_driver_points_at_the_goal_and_rests_after_the_place(system: System) -> None:
    """With the person aiming exactly at the goal (point_sigma 0), the driver's default
    frame noise (1.5 deg of aim jitter, 5 mm per joint) and the tracker's filter, the
    published targets over 100 frames average within 5 cm of the goal cell's centre."""
    system.deploy["processes"]["tracking"] = {"driver": "sim", "action_sources": ["planner", "test"]}
    system.start("tracking")
    system.open()
    skeletons = system.inbox(Skeleton)
    pointings = system.inbox(Pointing)
    system.wait_alive("tracking")
    skeletons.get(timeout=10)
    assert len(pointings) == 0  # at rest before any trial
    goal = centre(3, 10)
    person = PersonParams(p_point=1.0, point_sigma=0.0).to_mapping()
    scenario = Scenario(goals=(Goal(goal, 0),), seed=3, person=person)
    system.publish(TrialControl("start", 1, "G", "simple", scenario))
    pointings.get(timeout=10, start=99)
    targets = [m.target for m, _ in pointings.items[:100]]
    mean = (sum(t[0] for t in targets) / 100, sum(t[1] for t in targets) / 100)
    assert math.dist(mean, goal) < 0.05, mean
    assert all(m.arm == "right" and 0.5 < m.confidence <= 1.0 for m, _ in pointings.items[:100])
    system.publish(Action(1, 0, "place", (3, 10), goal, None))
    # After the place the arm comes down: a second of skeletons without any pointing.
    def quiet_second(_: Skeleton) -> bool:
        last = pointings.items[-1][1].stamp
        after = [h.stamp for _, h in skeletons.items if h.stamp > last]
        return len(after) >= 30
    skeletons.get(quiet_second, timeout=10)


def test_missing_recording_is_a_clear_error_at_start_up(system: System, tmp_path: Path) -> None:
    missing = tmp_path / "nowhere.csv"
    system.deploy["processes"]["tracking"] = {"driver": "file", "path": str(missing)}
    p = system.start("tracking")
    assert p.wait(timeout=30) == 2
    log = system.log_tail("tracking")
    assert "no such recording" in log and str(missing) in log


def test_sim_driver_runs_under_the_supervisor(system: System) -> None:
    system.deploy["processes"]["tracking"] = {"driver": "sim", "seed": 2}
    system.up()
    system.open()
    skeletons = system.inbox(Skeleton)
    system.wait_alive("tracking")
    skeletons.get(timeout=10, start=30)


@pytest.mark.parametrize(
    ("table", "key"),
    [({"driver": "file", "path": "x.csv", "bogus": 1}, "processes.tracking.bogus"),
     ({"driver": "file"}, "path"),
     ({"driver": "kinect2"}, "processes.tracking.driver"),
     ({"ray": "head"}, "ray"),
     ({"sensor_rpy": [0.0, 0.2]}, "processes.tracking.sensor_rpy")],
)
def test_deploy_errors_name_the_key(table: dict[str, object], key: str) -> None:
    from placemate.runtime.config import ConfigError, parse_deploy

    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        parse_deploy({"processes": {"tracking": table}})
