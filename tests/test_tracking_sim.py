"""The sim Kinect driver without a bus: the body it synthesises, and how it follows the trial."""

from __future__ import annotations

import math

import pytest

from drivers.kinect import SimKinectConfig, make_kinect
from drivers.kinect.sim import Body, SimKinect, pointing_pose, rest_pose
from drivers.person import PersonParams, SimulatedPerson
from processes.planner.model import Grid
from processes.tracking.pointing import PointingTracker, TrackingOptions
from runtime.config import DEFAULT_OBJECTS, TableConfig
from runtime.messages import Action, Goal, Scenario, TrialControl

pytestmark = pytest.mark.timeout(30)

TABLE = TableConfig()
GRID = Grid(TABLE.size, TABLE.grid)
OBJECTS = {o.name: o.xy for o in DEFAULT_OBJECTS}
FPS = 30.0


def sim(**kw: object) -> SimKinect:
    o = TrackingOptions()
    tracker = PointingTracker(o, TABLE.size)
    driver = make_kinect(SimKinectConfig(**kw), extrinsic=tracker.extrinsic, table=TABLE,  # type: ignore[arg-type]
                         objects=OBJECTS)
    assert isinstance(driver, SimKinect)
    return driver


def track(driver: SimKinect, seconds: float, t0: float = 0.0,
          tracker: PointingTracker | None = None) -> list:
    tr = tracker or PointingTracker(TrackingOptions(), TABLE.size)
    out = []
    for i in range(int(seconds * FPS)):
        f = driver.frame_at(t0 + i / FPS, 1 / FPS)
        out.append(tr.update(f.t, f.joints, f.confidence))
    return out


def test_rest_pose_is_no_gesture_and_the_body_faces_the_robot() -> None:
    body = Body(1.75, 0.75)
    j = rest_pose(body, (TABLE.size[0] + 0.25, 0.94))
    assert j["right_shoulder"][1] > j["left_shoulder"][1]  # facing -x: the right is +y
    assert j["head"][2] > j["neck"][2] > j["torso"][2] > j["left_knee"][2] > j["left_foot"][2]
    assert j["left_foot"][2] == pytest.approx(0.04 * 1.75 - 0.75)  # on the floor
    results = track(sim(), 2.0)
    assert all(r.pointing is None and all(a.state == "idle" for a in r.arms) for r in results)


@pytest.mark.parametrize("arm", ["left", "right"])
def test_noiseless_pointing_hits_every_cell_centre_within_1cm(arm: str) -> None:
    body = Body(1.75, 0.75)
    at = (TABLE.size[0] + 0.25, TABLE.size[1] / 2)
    tracker = PointingTracker(TrackingOptions(), TABLE.size)
    ext = tracker.extrinsic
    for ix in range(TABLE.grid[0]):
        for iy in range(TABLE.grid[1]):
            c = GRID.center((ix, iy))
            k = {n: ext.to_kinect(p) for n, p in pointing_pose(body, at, arm, c).items()}
            tr = PointingTracker(TrackingOptions(), TABLE.size)
            results = [tr.update(i / FPS, k, {n: 1.0 for n in k}) for i in range(12)]
            p = results[-1].pointing
            assert p is not None, (ix, iy)
            assert math.dist(p.target, c) < 0.01 and p.arm == arm


def test_noise_scatters_frames_but_the_mean_stays_on_target() -> None:
    driver = sim(seed=5)
    goal = GRID.center((2, 4))
    driver.point_at(goal)
    targets = [r.pointing.target for r in track(driver, 5.0) if r.pointing is not None]
    assert len(targets) > 100
    mx = sum(t[0] for t in targets) / len(targets)
    my = sum(t[1] for t in targets) / len(targets)
    spread = max(math.dist(t, (mx, my)) for t in targets)
    assert math.dist((mx, my), goal) < 0.03 and spread > 0.005


def test_the_arm_rests_between_different_targets() -> None:
    driver = sim(angular_noise=0.0, joint_noise=0.0)
    tracker = PointingTracker(TrackingOptions(), TABLE.size)
    a, b = GRID.center((2, 3)), GRID.center((6, 12))
    driver.point_at(a)
    first = track(driver, 1.5, tracker=tracker)
    driver.point_at(b)
    second = track(driver, 2.0, t0=1.5, tracker=tracker)
    assert first[-1].pointing is not None and math.dist(first[-1].pointing.target, a) < 0.01
    states = [r.arms[1].state for r in second]
    assert "idle" in states  # the gesture ended before the new one
    assert second[-1].pointing is not None and math.dist(second[-1].pointing.target, b) < 0.01


def test_the_driver_follows_the_trial_steps_of_the_person() -> None:
    driver = sim()
    person_params = PersonParams(p_point=0.7).to_mapping()
    scenario = Scenario(goals=(Goal((0.4, 0.6), 0), Goal((0.9, 1.5), 3)), seed=11, person=person_params)
    person = SimulatedPerson(scenario, OBJECTS, GRID)
    driver.on_trial(TrialControl("start", 4, "G", "complex", scenario))
    assert driver.wanted == person.pointing(0)
    for step in range(6):
        driver.on_action(Action(4, step, "hover", (1, 1), (0.1, 0.1), "here?"))
        assert driver.wanted == person.pointing(step + 1)
    driver.on_action(Action(5, 6, "wait", None, None, None))  # another trial's action
    assert driver.wanted == person.pointing(6)
    driver.on_action(Action(4, 6, "place", (1, 1), (0.1, 0.1), None))
    assert driver.wanted is None
    driver.on_trial(TrialControl("start", 5, "G", "simple", scenario))
    driver.on_trial(TrialControl("stop", 5, "G", "simple", None))
    assert driver.wanted is None


def test_bad_sim_config_names_the_field() -> None:
    for field, value in (("rate", 0.0), ("arm", "both"), ("height", 3.0), ("angular_noise", -1.0)):
        with pytest.raises(ValueError, match=field):
            SimKinectConfig(**{field: value})  # type: ignore[arg-type]
