"""The camera driver: the landmark-to-skeleton geometry on known arm poses, then the whole
driver (OpenCV reading, MediaPipe Pose's full model) on a real video of a person."""

from __future__ import annotations

import math
import statistics
import threading

import numpy as np
import pytest

from placemate.drivers.kinect import CAMERA_OPTICAL, CameraKinectConfig, KinectFrame
from placemate.drivers.kinect.camera import LANDMARKS, Intrinsics, landmarks_to_joints
from placemate.drivers.kinect.sim import Body, pointing_pose
from placemate.processes.tracking.pointing import PointingTracker, TrackingOptions
from placemate.runtime.config import ConfigError
from placemate.runtime.geometry import Extrinsic, Vec3
from tests.support.dancer import dancer_video

pytestmark = pytest.mark.timeout(120)

TABLE = (1.135, 1.88)
STAND = (TABLE[0] + 0.25, TABLE[1] / 2)
WEBCAM = Intrinsics(fx=554.3, fy=554.3, cx=320.0, cy=240.0)  # 640x480, 60 degrees across


def camera_at(distance: float) -> Extrinsic:
    """A camera `distance` metres in front of the person (horizontally), 1.35 m above the
    floor, looking at them and tilted 0.2 rad down."""
    return Extrinsic.from_pose((STAND[0] - distance, STAND[1], 0.6), (0.0, 0.2, 0.0))


def to_optical(k: Vec3) -> np.ndarray:
    """Kinect-frame point -> camera optical frame (the inverse of CAMERA_OPTICAL's mapping)."""
    return np.array([-k[1], -k[2], k[0]])


def landmarks_of(joints_optical: dict[str, np.ndarray]) -> np.ndarray:
    """33 MediaPipe landmarks that put each skeleton joint where it is: the groups a joint is
    the mean of straddle it (ears across the head, wrist and knuckle along the forearm)."""
    lm = np.full((LANDMARKS, 3), np.nan)
    j = joints_optical
    lm[0:11] = j["head"]  # the face
    across = (j["right_shoulder"] - j["left_shoulder"]) / np.linalg.norm(j["right_shoulder"] - j["left_shoulder"])
    lm[7], lm[8] = j["head"] - 0.07 * across, j["head"] + 0.07 * across
    for side, (sh, el, wr, idx, hip, knee, heel, toe) in {
        "left": (11, 13, 15, 19, 23, 25, 29, 31), "right": (12, 14, 16, 20, 24, 26, 30, 32),
    }.items():
        lm[sh], lm[el] = j[f"{side}_shoulder"], j[f"{side}_elbow"]
        forearm = (j[f"{side}_hand"] - j[f"{side}_elbow"]) / np.linalg.norm(j[f"{side}_hand"] - j[f"{side}_elbow"])
        lm[wr], lm[idx] = j[f"{side}_hand"] - 0.04 * forearm, j[f"{side}_hand"] + 0.04 * forearm
        lm[idx - 2] = lm[idx + 2] = j[f"{side}_hand"]  # pinky and thumb
        lm[hip], lm[knee] = j[f"{side}_hip"], j[f"{side}_knee"]
        lm[heel], lm[toe] = j[f"{side}_foot"] + [0, 0, 0.05], j[f"{side}_foot"] - [0, 0, 0.05]
        lm[heel - 2] = j[f"{side}_foot"]  # the ankle
    assert np.isfinite(lm).all()
    return lm


def observe(lm: np.ndarray, k: Intrinsics, rng: np.random.Generator, world_noise: float, pixel_noise: float,
            ) -> tuple[np.ndarray, np.ndarray]:
    """What MediaPipe reports for landmarks at `lm` (camera optical frame): world landmarks
    centred between the hips, and pixels; each with Gaussian noise."""
    hips = (lm[23] + lm[24]) / 2
    world = lm - hips + rng.normal(0.0, world_noise, lm.shape)
    pixels = np.stack([k.fx * lm[:, 0] / lm[:, 2] + k.cx, k.fy * lm[:, 1] / lm[:, 2] + k.cy], axis=1)
    return world, pixels + rng.normal(0.0, pixel_noise, pixels.shape)


@pytest.mark.parametrize("distance", [1.5, 2.0, 2.5])
@pytest.mark.parametrize(("arm", "target"), [("right", (0.40, 0.70)), ("left", (0.30, 1.40)),
                                             ("right", (0.85, 0.25))])
def test_projected_arm_poses_land_within_5cm_of_the_true_table_point(
    distance: float, arm: str, target: tuple[float, float]
) -> None:
    ext = camera_at(distance)
    body = Body(height=1.75, table_height=0.75)
    joints = {n: to_optical(ext.to_kinect(p)) for n, p in pointing_pose(body, STAND, arm, target).items()}
    lm = landmarks_of(joints)
    tracker = PointingTracker(TrackingOptions(sensor_xyz=ext.translation, sensor_rpy=(0.0, 0.2, 0.0)), TABLE)
    rng = np.random.default_rng(7)
    targets = []
    for i in range(30):
        world, pixels = observe(lm, WEBCAM, rng, world_noise=0.005, pixel_noise=1.0)
        skeleton = landmarks_to_joints(world, pixels, np.ones(LANDMARKS), WEBCAM)
        assert skeleton is not None
        result = tracker.update(i / 30, *skeleton)
        if result.pointing is not None:
            assert result.pointing.arm == arm
            targets.append(result.pointing.target)
    assert len(targets) >= 15
    mean = (statistics.fmean(t[0] for t in targets[-15:]), statistics.fmean(t[1] for t in targets[-15:]))
    assert math.dist(mean, target) < 0.05, (mean, target)


def test_exact_landmarks_give_the_exact_skeleton_and_hidden_ones_low_confidence() -> None:
    ext = camera_at(2.0)
    body = Body(height=1.75, table_height=0.75)
    table = pointing_pose(body, STAND, "right", (0.4, 0.7))
    joints = {n: to_optical(ext.to_kinect(p)) for n, p in table.items()}
    lm = landmarks_of(joints)
    world, pixels = observe(lm, WEBCAM, np.random.default_rng(0), 0.0, 0.0)
    visibility = np.ones(LANDMARKS)
    visibility[15] = 0.2  # the left wrist hidden
    found = landmarks_to_joints(world, pixels, visibility, WEBCAM)
    assert found is not None
    kinect, confidence = found
    for name in ("right_hand", "right_shoulder", "left_knee"):
        assert math.dist(ext.to_table(kinect[name]), table[name]) < 1e-6
    assert confidence["left_hand"] == pytest.approx(0.2) and confidence["right_hand"] == 1.0
    assert landmarks_to_joints(world, pixels, np.zeros(LANDMARKS), WEBCAM) is None


def test_a_real_video_gives_a_skeleton_in_nearly_every_frame_with_plausible_bones() -> None:
    from placemate.drivers.kinect.camera import CameraKinect

    video = dancer_video()
    driver = CameraKinect(CameraKinectConfig(video=str(video), realtime=False))
    frames: list[KinectFrame] = []
    enough = threading.Event()

    def on_frame(f: KinectFrame) -> None:
        frames.append(f)
        if len(frames) >= 60:
            enough.set()

    driver.start(on_frame)
    assert enough.wait(100), f"{len(frames)} skeletons; {driver.counts()}"
    driver.close()
    counts = driver.counts()
    assert counts["camera_dropped"] == 0
    assert counts["camera_no_person"] <= 0.05 * counts["camera_frames"], counts
    assert [f.t for f in frames[:3]] == pytest.approx([0.0, 0.04, 0.08])  # the file's 25 frames/s
    k = driver.intrinsics
    for f in frames:
        assert set(f.joints) == set(f.confidence) and len(f.joints) == 15
        for p in f.joints.values():  # every joint in front of the camera and inside the image
            o = to_optical(p)
            u, v = k.fx * o[0] / o[2] + k.cx, k.fy * o[1] / o[2] + k.cy
            assert o[2] > 0.5 and -20 <= u <= 518 + 20 and -20 <= v <= 496 + 20, (u, v)

    def bone(a: str, b: str) -> float:
        return statistics.median(math.dist(f.joints[a], f.joints[b]) for f in frames)

    # Adult proportions, metres (wide: MediaPipe's world scale is its model's, not a tape's).
    assert 0.25 <= bone("left_shoulder", "right_shoulder") <= 0.50
    for side in ("left", "right"):
        assert 0.18 <= bone(f"{side}_shoulder", f"{side}_elbow") <= 0.40
        assert 0.18 <= bone(f"{side}_elbow", f"{side}_hand") <= 0.40
        assert 0.30 <= bone(f"{side}_hip", f"{side}_knee") <= 0.55
        assert 0.30 <= bone(f"{side}_knee", f"{side}_foot") <= 0.55
    assert 1.0 <= statistics.median(f.joints["torso"][0] for f in frames) <= 6.0  # metres from the camera


def test_at_the_video_rate_frames_the_model_misses_are_dropped_and_counted_not_queued() -> None:
    """Played at its own 25 frames/s, the clip outpaces the model whenever the model takes
    over 40 ms: every frame read is then either handed on, dropped, or had no person, and
    the frames handed on keep the file's times (gaps where frames were dropped)."""
    from placemate.drivers.kinect.camera import CameraKinect

    driver = CameraKinect(CameraKinectConfig(video=str(dancer_video()), realtime=True))
    frames: list[KinectFrame] = []
    enough = threading.Event()

    def on_frame(f: KinectFrame) -> None:
        frames.append(f)
        if len(frames) >= 20:
            enough.set()

    driver.start(on_frame)
    assert enough.wait(60), driver.counts()
    driver.close()
    counts = driver.counts()
    accounted = len(frames) + counts["camera_dropped"] + counts["camera_no_person"]
    assert counts["camera_frames"] - accounted in (0, 1), counts  # one may be waiting in the slot
    times = [f.t for f in frames]
    assert times == sorted(times) and all(abs(t * 25 - round(t * 25)) < 1e-6 for t in times)


def test_the_view_draws_the_pointing_ray_to_its_table_target() -> None:
    import cv2

    from placemate.drivers.kinect.camera import annotate, jpeg_of
    from placemate.runtime.messages import Pointing

    ext = camera_at(2.0)
    target = (0.85, 0.6)
    origin = pointing_pose(Body(1.75, 0.75), STAND, "right", target)["right_shoulder"]
    drawn = annotate(np.full((480, 640, 3), 128, np.uint8), None, None, Pointing("right", origin, target, 0.9),
                     WEBCAM, ext)
    image = cv2.imdecode(np.frombuffer(jpeg_of(drawn, 80), np.uint8), cv2.IMREAD_COLOR)
    o = to_optical(ext.to_kinect((target[0], target[1], 0.0)))
    u, v = round(WEBCAM.fx * o[0] / o[2] + WEBCAM.cx), round(WEBCAM.fy * o[1] / o[2] + WEBCAM.cy)
    near = image[max(0, v - 10):v + 11, max(0, u - 10):u + 11].astype(int)
    assert np.count_nonzero((near[:, :, 2] > 200) & (near[:, :, 1] < 80)) > 20  # red around the target
    assert np.count_nonzero((image[:, :, 2].astype(int) - image[:, :, 1]) > 100) < 0.05 * 640 * 480


@pytest.mark.parametrize(
    ("fields", "field"),
    [({"device": -1}, "device"), ({"fps": 0.0}, "fps"), ({"fx": 500.0}, "fx"), ({"width": 8}, "width"),
     ({"min_tracking": 1.5}, "min_tracking"), ({"preview_port": 70000}, "preview_port"),
     ({"image_rate": -1.0}, "image_rate"), ({"image_rate": 100.0}, "image_rate"), ({"image_width": 8}, "image_width")],
)
def test_bad_camera_fields_name_the_field(fields: dict[str, object], field: str) -> None:
    with pytest.raises(ValueError, match=field):
        CameraKinectConfig(**fields)  # type: ignore[arg-type]


def test_a_missing_video_names_the_field(tmp_path: object) -> None:
    from placemate.drivers.kinect.camera import CameraKinect

    with pytest.raises(ConfigError, match="video: no such video file"):
        CameraKinect(CameraKinectConfig(video="/nonexistent/clip.avi"))


def test_camera_optical_frame_maps_forward_left_up() -> None:
    assert CAMERA_OPTICAL.to_kinect((0.0, 0.0, 2.0)) == (2.0, -0.0, -0.0)  # along the lens: depth
    assert CAMERA_OPTICAL.to_kinect((1.0, 0.0, 0.0))[1] == -1.0  # image right: the sensor's right
    assert CAMERA_OPTICAL.to_kinect((0.0, 1.0, 0.0))[2] == -1.0  # image down: down


def test_images_are_due_a_period_apart_without_bursts_after_a_gap() -> None:
    from placemate.drivers.kinect.camera import next_due

    assert next_due(0.0, 100.0, 0.2) == pytest.approx(100.2)  # the first: a fresh start
    assert next_due(100.2, 100.23, 0.2) == pytest.approx(100.4)  # a frame late: the rate kept
    assert next_due(100.4, 103.0, 0.2) == pytest.approx(103.2)  # after a gap: no burst to catch up
    due, sent = 0.0, []
    for frame in range(300):  # 30 frames/s for 10 s
        now = frame / 30
        if now >= due:
            due = next_due(due, now, 0.2)
            sent.append(now)
    assert len(sent) in (49, 50, 51)  # 5 a second
    # Each on the first frame at or after its due time: never closer than a period less a frame.
    assert min(b - a for a, b in zip(sent, sent[1:], strict=False)) > 0.2 - 1 / 30 - 1e-9


def test_the_driver_sends_its_drawn_view_scaled_to_image_width() -> None:
    import cv2

    from placemate.drivers.kinect.camera import CameraKinect
    from placemate.runtime.messages import CameraImage

    config = CameraKinectConfig(video=str(dancer_video()), realtime=False, image_rate=5.0, image_width=320)
    driver = CameraKinect(config)
    images: list[CameraImage] = []
    enough = threading.Event()

    def sink(image: CameraImage) -> None:
        images.append(image)
        if len(images) >= 3:
            enough.set()

    driver.send_images(sink)
    driver.start(lambda frame: None)
    try:
        assert enough.wait(90), driver.counts()
    finally:
        driver.close()
    assert all((im.width, im.height) == (320, 306) for im in images)  # 518x496 scaled, aspect kept
    view = cv2.imdecode(np.frombuffer(images[-1].jpeg, np.uint8), cv2.IMREAD_COLOR)
    assert view.shape == (306, 320, 3)
    b, g, r = (view[:, :, i].astype(int) for i in range(3))
    assert np.count_nonzero((g > 170) & (r < 110) & (b < 110)) > 100  # the skeleton drawn
    assert driver.counts()["camera_images"] == len(images)
