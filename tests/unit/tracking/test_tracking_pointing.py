"""Tracking, pure: extrinsic, table-plane hits, the detection rule, the One Euro filter."""

from __future__ import annotations

import math
from collections.abc import Mapping

import pytest

from placemate.processes.tracking.filter import OneEuro2D
from placemate.processes.tracking.pointing import PointingTracker, TrackingOptions
from placemate.runtime.geometry import Extrinsic, Vec3, table_hit
from placemate.runtime.messages import JOINT_NAMES

pytestmark = pytest.mark.timeout(30)

TABLE = (1.135, 1.88)
GRID = (9, 15)
FPS = 30.0
# A person 1.75 m tall across the table from the robot, facing it (toward -x): the
# person's right is +y. Heights above the table top (table 0.75 m above the floor).
STAND = (TABLE[0] + 0.35, TABLE[1] / 2)
SHOULDER_Z = 0.68
ARM = 0.6  # shoulder to hand


def centre(ix: int, iy: int) -> tuple[float, float]:
    return ((ix + 0.5) * TABLE[0] / GRID[0], (iy + 0.5) * TABLE[1] / GRID[1])


def body(arm_dirs: Mapping[str, Vec3] | None = None, elbow_bend: float = 0.0) -> dict[str, Vec3]:
    """Joints in the table frame; each arm in `arm_dirs` is straight along its direction
    (from the shoulder), the others hang at rest."""
    x, y = STAND
    j: dict[str, Vec3] = {
        "head": (x, y, 0.88), "neck": (x, y, 0.68), "torso": (x, y, 0.42),
        "left_hip": (x, y - 0.1, 0.16), "right_hip": (x, y + 0.1, 0.16),
        "left_knee": (x, y - 0.1, -0.25), "right_knee": (x, y + 0.1, -0.25),
        "left_foot": (x, y - 0.1, -0.7), "right_foot": (x, y + 0.1, -0.7),
    }
    for side, sign in (("left", -1.0), ("right", 1.0)):
        s = (x, y + sign * 0.19, SHOULDER_Z)
        j[f"{side}_shoulder"] = s
        d = (arm_dirs or {}).get(side)
        if d is None:  # rest: hanging, forearm 15 degrees forward
            e = (s[0], s[1], s[2] - 0.3)
            h = (e[0] - 0.3 * math.sin(math.radians(15)), e[1], e[2] - 0.3 * math.cos(math.radians(15)))
        else:
            n = math.sqrt(sum(c * c for c in d))
            u = (d[0] / n, d[1] / n, d[2] / n)
            e = (s[0] + 0.3 * u[0], s[1] + 0.3 * u[1], s[2] + 0.3 * u[2])
            # bend the forearm upward in the vertical plane of the arm, by elbow_bend degrees
            b = math.radians(elbow_bend)
            horiz = math.hypot(u[0], u[1])
            up = (-u[2] * u[0] / horiz, -u[2] * u[1] / horiz, horiz) if horiz > 1e-9 else (1.0, 0.0, 0.0)
            f = tuple(math.cos(b) * u[i] + math.sin(b) * up[i] for i in range(3))
            h = (e[0] + 0.3 * f[0], e[1] + 0.3 * f[1], e[2] + 0.3 * f[2])
        j[f"{side}_elbow"] = e
        j[f"{side}_hand"] = h
    return j


def toward(side: str, target: tuple[float, float]) -> dict[str, Vec3]:
    sign = -1.0 if side == "left" else 1.0
    s = (STAND[0], STAND[1] + sign * 0.19, SHOULDER_Z)
    return {side: (target[0] - s[0], target[1] - s[1], -s[2])}


def run(tracker: PointingTracker, table_joints: Mapping[str, Vec3], frames: int = 15,
        conf: Mapping[str, float] | None = None, t0: float = 0.0) -> list:
    """Feed the same pose for `frames` frames; the Kinect sees it through the extrinsic."""
    ext = tracker.extrinsic
    k = {n: ext.to_kinect(p) for n, p in table_joints.items()}
    c = dict(conf) if conf is not None else {n: 1.0 for n in k}
    return [tracker.update(t0 + i / FPS, k, c) for i in range(frames)]


def tracker(**kw: object) -> PointingTracker:
    return PointingTracker(TrackingOptions(**kw), TABLE)  # type: ignore[arg-type]


def test_extrinsic_round_trip_and_default_pose() -> None:
    ext = Extrinsic.from_pose((-0.19, 0.94, 0.74), (0.1, 0.25, -0.3))
    p = (1.2, -0.4, 0.3)
    back = ext.to_table(ext.to_kinect(p))
    assert math.dist(back, p) < 1e-12
    # The default sensor looks along +x (at the person), tilted down: a point straight
    # ahead in the Kinect frame lies lower in the table frame than the sensor.
    d = Extrinsic.from_pose(TrackingOptions().sensor_xyz, TrackingOptions().sensor_rpy)
    ahead = d.to_table((2.0, 0.0, 0.0))
    assert ahead[0] > 1.5 and ahead[2] < d.translation[2] and abs(ahead[1] - 0.94) < 1e-9


def test_table_hit_cases() -> None:
    assert table_hit((1.5, 0.9, 0.7), (-1.0, 0.0, -1.0), TABLE) == pytest.approx((0.8, 0.9))
    assert table_hit((1.5, 0.9, 0.7), (-1.0, 0.0, 0.2), TABLE) is None  # rises
    assert table_hit((1.5, 0.9, 0.7), (-1.0, 0.0, 0.0), TABLE) is None  # level
    assert table_hit((1.5, 0.9, -0.1), (-1.0, 0.0, -1.0), TABLE) is None  # starts below
    assert table_hit((1.5, 0.9, 0.7), (-1.0, 3.0, -1.0), TABLE) is None  # lands off the side
    # Within a margin an off-table hit is reported where it lands, not moved onto the table.
    assert table_hit((1.5, 0.9, 0.7), (-1.0, 1.1, -0.7), TABLE, 0.15) == pytest.approx((0.5, 2.0))
    assert table_hit((1.5, 0.9, 0.7), (-1.0, 1.2, -0.7), TABLE, 0.15) is None  # 0.2 m off


@pytest.mark.parametrize("ray", ["shoulder", "elbow"])
@pytest.mark.parametrize("side", ["left", "right"])
def test_targets_within_1cm_of_every_reachable_cell(side: str, ray: str) -> None:
    worst = 0.0
    missed = []
    for ix in range(GRID[0]):
        for iy in range(GRID[1]):
            c = centre(ix, iy)
            results = run(tracker(ray=ray), body(toward(side, c)))
            p = results[-1].pointing
            if p is None:
                missed.append((ix, iy))
                continue
            assert p.arm == side
            worst = max(worst, math.dist(p.target, c))
    assert not missed  # even the row nearest the person, 0.35 m off the table edge
    assert worst < 0.01


def test_elbow_ray_follows_the_forearm_not_the_arm() -> None:
    c = centre(4, 7)
    pose = body(toward("right", c), elbow_bend=12.0)  # forearm 12 degrees above the arm line
    shoulder = run(tracker(ray="shoulder"), pose)[-1].pointing
    elbow = run(tracker(ray="elbow"), pose)[-1].pointing
    assert shoulder is not None and elbow is not None
    assert elbow.target[0] < shoulder.target[0] - 0.1  # the forearm's ray reaches farther


def test_rest_ceiling_and_off_table_give_no_target() -> None:
    assert all(r.pointing is None for r in run(tracker(), body()))
    rest = run(tracker(), body())[-1]
    assert all(a.state == "idle" for a in rest.arms)
    ceiling = run(tracker(), body({"right": (-0.3, 0.1, 1.0), "left": (-0.2, -0.1, 0.9)}))
    assert all(r.pointing is None for r in ceiling)
    assert ceiling[-1].arms[1].state == "raised"  # raised, but its ray rises
    side = run(tracker(), body({"right": (0.0, 1.0, -0.5)}))  # out to the person's right
    assert all(r.pointing is None for r in side)
    beyond = run(tracker(), body({"right": (-1.0, 0.0, -0.15)}))  # past the robot's edge
    assert all(r.pointing is None for r in beyond)
    assert beyond[-1].arms[1].state == "raised"


def test_aims_just_past_an_edge_are_reported_where_they_land() -> None:
    """The spread of an aim at an edge cell reaches past the edge: those frames keep their
    off-table target (within edge_margin), so a gesture's targets do not lean inward."""
    just_past = (-0.10, centre(0, 7)[1])
    p = run(tracker(), body(toward("right", just_past)))[-1].pointing
    assert p is not None and math.dist(p.target, just_past) < 0.01
    assert all(r.pointing is None for r in run(tracker(edge_margin=0.0), body(toward("right", just_past))))
    with pytest.raises(ValueError, match="edge_margin"):
        TrackingOptions(edge_margin=-0.1)


def test_missing_nan_and_low_confidence_joints_give_no_pointing() -> None:
    pose = body(toward("right", centre(3, 9)))
    assert run(tracker(), pose)[-1].pointing is not None
    no_hand = {k: v for k, v in pose.items() if k != "right_hand"}
    assert all(r.pointing is None for r in run(tracker(), no_hand))
    nan = {**pose, "right_elbow": (math.nan, 0.0, 0.0)}
    assert all(r.pointing is None for r in run(tracker(), nan))
    low = {n: 1.0 for n in JOINT_NAMES} | {"right_shoulder": 0.5}
    assert all(r.pointing is None for r in run(tracker(), pose, conf=low))
    no_spine = {k: v for k, v in pose.items() if k != "neck"}
    assert all(r.pointing is None for r in run(tracker(), no_spine))


def test_minimum_duration_and_release() -> None:
    o = TrackingOptions()
    pose = body(toward("right", centre(3, 9)))
    tr = tracker()
    results = run(tr, pose, frames=30)
    first = next(r.t for r in results if r.pointing is not None)
    assert first == pytest.approx(o.min_duration, abs=1.5 / FPS)
    # A pose held for less than min_duration, then dropped, is never a gesture.
    tr = tracker()
    short = run(tr, pose, frames=int(o.min_duration * FPS) - 1)
    short += run(tr, body(), frames=10, t0=short[-1].t + 1 / FPS)
    assert all(r.pointing is None and r.arms[1].state != "raised" for r in short)
    # One bad frame inside a gesture costs that frame only, not the gesture.
    tr = tracker()
    held = run(tr, pose, frames=20)
    t = held[-1].t + 1 / FPS
    ext = tr.extrinsic
    k = {n: ext.to_kinect(p) for n, p in pose.items()}
    gap = tr.update(t, {n: p for n, p in k.items() if n != "right_hand"}, {n: 1.0 for n in k})
    assert gap.pointing is None and gap.arms[1].state == "raised"
    after = tr.update(t + 1 / FPS, k, {n: 1.0 for n in k})
    assert after.pointing is not None


def test_hysteresis_keeps_a_gesture_that_sags_between_the_thresholds() -> None:
    o = TrackingOptions()
    tr = tracker()
    straight = body(toward("right", centre(4, 7)))
    results = run(tr, straight, frames=20)
    assert results[-1].pointing is not None
    bent = (o.bend_enter + o.bend_exit) / 2  # fails enter, passes exit
    sagged = run(tr, body(toward("right", centre(4, 7)), elbow_bend=bent), frames=20, t0=1.0)
    assert sagged[-1].arms[1].state == "raised" and sagged[-1].arms[1].pose == "hold"
    fresh = run(tracker(), body(toward("right", centre(4, 7)), elbow_bend=bent), frames=20)
    assert all(r.arms[1].state == "idle" for r in fresh)  # the same pose cannot start one


def test_both_arms_pointing_publish_the_more_confident() -> None:
    pose = body({**toward("left", centre(2, 3)), **toward("right", centre(2, 11))})
    conf = {n: 1.0 for n in JOINT_NAMES} | {"left_hand": 0.8}
    p = run(tracker(), pose, conf=conf)[-1].pointing
    assert p is not None and p.arm == "right" and p.confidence == pytest.approx(1.0)


@pytest.mark.parametrize("speed", [0.05, 0.2, 0.5, 1.5])  # m/s across the table
def test_one_euro_lags_at_most_one_frame_on_a_sweep(speed: float) -> None:
    o = TrackingOptions()
    f = OneEuro2D(o.filter_min_cutoff, o.filter_beta, o.filter_d_cutoff)
    lag = 0.0
    for i in range(90):
        t = i / FPS
        x, y = f(t, (speed * t, 0.3))
        assert y == pytest.approx(0.3)
        lag = max(lag, speed * t - x)
    assert lag <= speed / FPS * 1.001  # the target travels speed/FPS in one frame


def test_one_euro_smooths_a_still_target() -> None:
    import random

    o = TrackingOptions()
    rng = random.Random(1)
    f = OneEuro2D(o.filter_min_cutoff, o.filter_beta, o.filter_d_cutoff)
    raw, out = [], []
    for i in range(600):
        p = (0.5 + rng.gauss(0, 0.01), 0.9 + rng.gauss(0, 0.01))  # 1 cm of jitter
        raw.append(p[0])
        out.append(f(i / FPS, p)[0])

    def spread(v: list[float]) -> float:
        m = sum(v) / len(v)
        return math.sqrt(sum((a - m) ** 2 for a in v) / len(v))

    assert spread(out) < 0.7 * spread(raw)


def test_a_new_gesture_starts_where_it_points() -> None:
    tr = tracker()
    a, b = centre(2, 3), centre(6, 12)
    first = run(tr, body(toward("right", a)), frames=20)
    rest = run(tr, body(), frames=10, t0=1.0)
    second = run(tr, body(toward("right", b)), frames=20, t0=2.0)
    assert first[-1].pointing is not None and rest[-1].pointing is None
    p = next(r.pointing for r in second if r.pointing is not None)
    assert math.dist(p.target, b) < 0.01  # no smoothing across gestures


def test_a_turning_ray_gives_no_target_until_it_is_steady() -> None:
    """The arm sweeps from one cell to another at about 150 deg/s, then holds: while it
    turns it is raised and straight, but gives no target (past the sweep's first 3 frames,
    0.1 s, in which the window's slope catches up); once held it does. With a steady_speed
    above the sweep's speed every frame gives a target."""
    a, b = centre(1, 3), centre(7, 11)
    frames = [body(toward("right", a))] * 15
    sweep = 12  # frames: 0.4 s
    for i in range(1, sweep + 1):
        w = i / sweep
        frames.append(body(toward("right", (a[0] + w * (b[0] - a[0]), a[1] + w * (b[1] - a[1])))))
    frames += [body(toward("right", b))] * 15

    def feed(tr: PointingTracker) -> list:
        ext = tr.extrinsic
        out = []
        for i, pose in enumerate(frames):
            k = {n: ext.to_kinect(p) for n, p in pose.items()}
            out.append(tr.update(i / FPS, k, {n: 1.0 for n in k}))
        return out

    results = feed(tracker())
    turning = results[15 + 3: 15 + sweep]
    assert all(r.arms[1].state == "raised" and r.arms[1].pose == "enter" for r in results[15:])
    assert all(r.pointing is None for r in turning)
    assert all(r.arms[1].speed is not None and r.arms[1].speed > 50.0 for r in turning)
    held = [r for r in results[15 + sweep:] if r.pointing is not None]
    assert len(held) >= 8 and all(math.dist(r.pointing.target, b) < 0.01 for r in held)
    assert math.dist(held[0].pointing.target, b) < 0.01  # a steady spell starts at its raw hit
    lax = feed(tracker(steady_speed=1000.0))
    assert all(r.pointing is not None for r in lax[15: 15 + sweep])


@pytest.mark.parametrize(
    ("field", "value"),
    [("ray", "head"), ("min_confidence", 1.5), ("raise_exit", 0.0), ("bend_exit", 1.0),
     ("min_duration", -1.0), ("filter_min_cutoff", 0.0), ("steady_speed", 0.0), ("steady_window", 0.0),
     ("steady_window", 5.0)],
)
def test_bad_options_name_the_field(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        TrackingOptions(**{field: value})  # type: ignore[arg-type]
