"""The sim Kinect driver without a bus: the body it synthesises, and how it follows the trial."""

from __future__ import annotations

import math

import pytest

from placemate.drivers.kinect import SimKinectConfig, make_kinect
from placemate.drivers.kinect.sim import REAIM_TIME, Body, SimKinect, pointing_pose, rest_pose
from placemate.drivers.sim.person import PersonParams, SimulatedPerson
from placemate.processes.tracking.pointing import PointingTracker, TrackingOptions
from placemate.runtime.config import DEFAULT_OBJECTS, TableConfig
from placemate.runtime.grid import Grid
from placemate.runtime.messages import Action, Goal, Scenario, TrialControl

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


def test_a_raised_arm_swings_to_a_new_target_without_resting() -> None:
    """A new aim while the arm is up is a re-aim: the gesture goes on (the arm is never
    idle in between) and the targets move to the new point. The swing (1.2 m across the
    table in REAIM_TIME) turns the ray too fast to be steady: only its first frame or two,
    before the window's slope catches up, give a target between the aims."""
    driver = sim(angular_noise=0.0, joint_noise=0.0)
    tracker = PointingTracker(TrackingOptions(), TABLE.size)
    a, b = GRID.center((2, 3)), GRID.center((6, 12))
    driver.point_at(a)
    first = track(driver, 1.5, tracker=tracker)
    driver.point_at(b)
    second = []
    between = 0  # swing frames whose target is neither aim
    for i in range(60):
        f = driver.frame_at(1.5 + i / FPS, 1 / FPS)
        r = tracker.update(f.t, f.joints, f.confidence)
        second.append(r)
        if r.pointing is not None and min(math.dist(r.pointing.target, a), math.dist(r.pointing.target, b)) > 0.02:
            between += 1
    assert first[-1].pointing is not None and math.dist(first[-1].pointing.target, a) < 0.01
    assert all(r.arms[1].state == "raised" for r in second)
    assert second[-1].pointing is not None and math.dist(second[-1].pointing.target, b) < 0.01
    assert between <= 2
    assert sum(r.pointing is None for r in second) >= 0.6 * REAIM_TIME * FPS
    driver.point_at(None)
    rest = track(driver, 1.0, t0=3.5, tracker=tracker)
    assert rest[-1].arms[1].state == "idle"
    # Lowering: only the first frames, before the slope catches up, still give a target.
    assert sum(r.pointing is not None for r in rest) <= 3


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_each_steps_mean_target_is_the_persons_aim_as_the_aim_changes_step_by_step(seed: int) -> None:
    """The person re-aims at every step (goal plus 12 cm of pointing noise); steps are
    1.2 s apart as in a runtime trial (the arm's hover, then the planner's 1 s window). The
    targets the tracker reports in a step average within 5 cm of that step's aim: neither
    the arm's swing nor its rising or lowering pulls them toward the person."""
    driver = sim(seed=seed)
    tracker = PointingTracker(TrackingOptions(), TABLE.size)
    scenario = Scenario(goals=(Goal(GRID.center((3, 8)), 0),), seed=seed, person=PersonParams().to_mapping())
    driver.on_trial(TrialControl("start", 1, "G", "simple", scenario))
    step_s = 1.2
    checked = 0
    for step in range(12):
        aim = driver.wanted
        results = track(driver, step_s, t0=step * step_s, tracker=tracker)
        targets = [r.pointing.target for r in results if r.pointing is not None]
        if aim is not None:
            assert len(targets) >= 10, (step, aim)
            mean = (sum(t[0] for t in targets) / len(targets), sum(t[1] for t in targets) / len(targets))
            assert math.dist(mean, aim) < 0.05, (step, aim, mean)
            checked += 1
        driver.on_action(Action(1, step, "hover", (1, 1), (0.1, 0.1), "here?"))
    assert checked >= 6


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


def test_time_scale_stamps_frames_in_simulated_seconds() -> None:
    """time_scale 10: frames come 10 times as often, `rate` per simulated second, and the
    person moves in simulated time (the arm is up after RAISE_TIME simulated seconds)."""
    import threading
    import time

    from placemate.drivers.kinect import KinectFrame

    driver = sim(time_scale=10.0, angular_noise=0.0, joint_noise=0.0)
    goal = GRID.center((4, 7))
    driver.point_at(goal)
    frames: list[KinectFrame] = []
    arrived: list[float] = []
    done = threading.Event()

    def on_frame(f: KinectFrame) -> None:
        frames.append(f)
        arrived.append(time.monotonic())
        if len(frames) == 45:
            done.set()

    driver.start(on_frame)
    try:
        assert done.wait(10.0)
    finally:
        driver.close()
    gaps = sorted(b.t - a.t for a, b in zip(frames[:44], frames[1:45], strict=True))
    assert 0.8 / FPS < gaps[len(gaps) // 2] < 1.5 / FPS
    ratio = (frames[44].t - frames[0].t) / (arrived[44] - arrived[0])  # simulated s per wall s
    assert 8.0 < ratio < 12.0
    tracker = PointingTracker(TrackingOptions(), TABLE.size)
    results = [tracker.update(f.t, f.joints, f.confidence) for f in frames[:45]]
    last = results[-1].pointing
    assert last is not None and math.dist(last.target, goal) < 0.01


def test_bad_sim_config_names_the_field() -> None:
    for field, value in (("rate", 0.0), ("arm", "both"), ("height", 3.0), ("angular_noise", -1.0),
                         ("time_scale", 0.0), ("time_scale", float("nan"))):
        with pytest.raises(ValueError, match=field):
            SimKinectConfig(**{field: value})  # type: ignore[arg-type]
