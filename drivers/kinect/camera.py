"""The `camera` Kinect: an ordinary camera or a video file, body landmarks from MediaPipe Pose.

MediaPipe gives 33 landmarks twice: in the image (normalised pixels) and in the "world"
(metres, axes along the camera's but centred between the hips). The hips' distance from the
camera is what the world landmarks lack; it is the translation that lays the world
landmarks onto their image positions through the camera's intrinsics, solved per frame by
linear least squares (3 unknowns, every landmark weighted by its visibility). Depth along
the camera's axis is therefore the least certain direction: it rests on the body's apparent
size in the image.

Frames: a reader thread keeps only the newest frame; when the model is slower than the
camera, older frames are dropped and counted (`camera_dropped`) rather than queued. A video
file with `realtime = false` is read frame by frame instead, nothing dropped.

What the tracker made of a frame (the skeleton, the pointing ray) is drawn on it for the
operator: served over HTTP (`preview_port`) and, `image_rate` times a second, handed to
the process as a `camera/image` message (the face's camera view, Foxglove's `/camera`).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from placemate.drivers.kinect import CAMERA_OPTICAL, XYZ, CameraKinectConfig, KinectFrame
from placemate.runtime.config import ConfigError
from placemate.runtime.geometry import Extrinsic
from placemate.runtime.messages import JOINT_NAMES, MAX_JPEG, CameraImage, Pointing

DEFAULT_HFOV = 60.0  # degrees: a typical webcam's horizontal field of view
LANDMARKS = 33
# Each skeleton joint as the mean of MediaPipe Pose landmarks (indices of its 33).
JOINT_LANDMARKS: dict[str, tuple[int, ...]] = {
    "head": (7, 8),  # between the ears: the head's centre, as a depth sensor's head joint
    "neck": (11, 12),  # on the shoulder line
    "torso": (11, 12, 23, 24),
    "left_shoulder": (11,),
    "left_elbow": (13,),
    "left_hand": (15, 19),  # wrist and index knuckle: the palm
    "right_shoulder": (12,),
    "right_elbow": (14,),
    "right_hand": (16, 20),
    "left_hip": (23,),
    "left_knee": (25,),
    "left_foot": (29, 31),  # heel and toe
    "right_hip": (24,),
    "right_knee": (26,),
    "right_foot": (30, 32),
}
_GROUPS = [JOINT_LANDMARKS[name] for name in JOINT_NAMES]
_MEAN = np.zeros((len(JOINT_NAMES), LANDMARKS))
for _row, _group in enumerate(_GROUPS):
    _MEAN[_row, list(_group)] = 1.0 / len(_group)


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels."""

    fx: float
    fy: float
    cx: float
    cy: float

    @classmethod
    def for_image(cls, config: CameraKinectConfig, width: int, height: int) -> Intrinsics:
        """The config's intrinsics; zeros become a DEFAULT_HFOV view centred on the image."""
        f = (width / 2) / math.tan(math.radians(DEFAULT_HFOV / 2))
        return cls(
            fx=config.fx or f, fy=config.fy or f,
            cx=config.cx or width / 2, cy=config.cy or height / 2,
        )


def hips_translation(world: np.ndarray, pixels: np.ndarray, weights: np.ndarray, k: Intrinsics) -> np.ndarray:
    """The camera-frame position of the world landmarks' origin (between the hips).

    A landmark at world point P and pixel (px, py) satisfies, for the translation t,
    (P_x + t_x) = u (P_z + t_z) and (P_y + t_y) = v (P_z + t_z) with u = (px - cx) / fx,
    v = (py - cy) / fy: two equations linear in t per landmark."""
    u = (pixels[:, 0] - k.cx) / k.fx
    v = (pixels[:, 1] - k.cy) / k.fy
    n = len(world)
    a = np.zeros((2 * n, 3))
    b = np.empty(2 * n)
    a[:n, 0] = 1.0
    a[:n, 2] = -u
    b[:n] = u * world[:, 2] - world[:, 0]
    a[n:, 1] = 1.0
    a[n:, 2] = -v
    b[n:] = v * world[:, 2] - world[:, 1]
    w = np.sqrt(np.concatenate([weights, weights]))
    t, *_ = np.linalg.lstsq(a * w[:, None], b * w, rcond=None)
    return np.asarray(t)


def landmarks_to_joints(
    world: np.ndarray, pixels: np.ndarray, visibility: np.ndarray, k: Intrinsics
) -> tuple[dict[str, XYZ], dict[str, float]] | None:
    """The skeleton in the Kinect frame from one frame's landmarks: `world` (33, 3) metres,
    `pixels` (33, 2), `visibility` (33,) 0..1. A joint's confidence is the least visibility
    of its landmarks. None when too few landmarks are visible to place the body (or it would
    lie behind the camera)."""
    weights = np.clip(visibility, 0.0, 1.0)
    if np.count_nonzero(weights > 0.5) < 4:
        return None
    t = hips_translation(world, pixels, weights, k)
    if not t[2] > 0.1:
        return None
    cam = _MEAN @ (world + t)
    joints: dict[str, XYZ] = {}
    confidence: dict[str, float] = {}
    for name, p, group in zip(JOINT_NAMES, cam.tolist(), _GROUPS, strict=True):
        joints[name] = CAMERA_OPTICAL.to_kinect((p[0], p[1], p[2]))
        confidence[name] = float(min(weights[i] for i in group))
    return joints, confidence


class PoseModel:
    """MediaPipe Pose's "full" model (the one its wheel ships; lite and heavy are downloaded
    on first use, which a robot cannot rely on)."""

    def __init__(self, min_detection: float = 0.5, min_tracking: float = 0.5) -> None:
        try:
            from mediapipe.python.solutions import pose as mp_pose
        except ImportError as e:
            raise ConfigError(
                "driver", f"the camera driver needs MediaPipe Pose ({e}): install it with "
                "`pip install -e '.[camera]' && bash scripts/camera-deps.sh` (docs/tracking.md, camera)") from None
        self._pose = mp_pose.Pose(static_image_mode=False, model_complexity=1, smooth_landmarks=True,
                                  min_detection_confidence=min_detection, min_tracking_confidence=min_tracking)

    def landmarks(self, bgr: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(world (33, 3) metres, pixels (33, 2), visibility (33,)) of the person, or None."""
        import cv2

        result = self._pose.process(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
        if result.pose_world_landmarks is None or result.pose_landmarks is None:
            return None
        h, w = bgr.shape[:2]
        world = np.array([(p.x, p.y, p.z) for p in result.pose_world_landmarks.landmark])
        image = result.pose_landmarks.landmark
        pixels = np.array([(p.x * w, p.y * h) for p in image])
        visibility = np.array([p.visibility for p in image])
        return world, pixels, visibility

    def close(self) -> None:
        self._pose.close()


def open_capture(config: CameraKinectConfig) -> Any:
    """The OpenCV capture for the config, or a ConfigError naming the field."""
    import cv2

    if config.video:
        from pathlib import Path

        if not Path(config.video).is_file():
            raise ConfigError("video", f"no such video file: {config.video}")
        cap = cv2.VideoCapture(config.video)
        if not cap.isOpened():
            raise ConfigError("video", f"OpenCV cannot read {config.video} (not a video it can decode)")
        return cap
    cap = cv2.VideoCapture(config.device)
    if not cap.isOpened():
        raise ConfigError("device", f"no camera at index {config.device} (is it plugged in? try `device = 1`)")
    cap.set(cv2.CAP_PROP_FRAME_WIDTH, config.width)
    cap.set(cv2.CAP_PROP_FRAME_HEIGHT, config.height)
    cap.set(cv2.CAP_PROP_FPS, config.fps)
    return cap


VIDEO_SUFFIXES = (".avi", ".mp4", ".mov", ".mkv", ".webm", ".m4v")


def video_skeletons(
    config: CameraKinectConfig, max_frames: int = 0
) -> Iterator[tuple[float, tuple[dict[str, XYZ], dict[str, float]] | None]]:
    """Every frame of `config.video` in order, as fast as the model runs (no dropping):
    (time in the file, the skeleton or None without a person). `max_frames` > 0 stops early."""
    import cv2

    model = PoseModel(config.min_detection, config.min_tracking)
    cap = open_capture(config)
    try:
        rate = cap.get(cv2.CAP_PROP_FPS)
        rate = rate if math.isfinite(rate) and rate > 0 else config.fps
        k = Intrinsics.for_image(config, int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)),
                                 int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
        index = 0
        while max_frames <= 0 or index < max_frames:
            ok, image = cap.read()
            if not ok:
                return
            found = model.landmarks(image)
            yield index / rate, None if found is None else landmarks_to_joints(*found, k)
            index += 1
    finally:
        cap.release()
        model.close()


# Landmark pairs drawn as the skeleton: arms, shoulders, hips, trunk and legs.
BONES = ((11, 13), (13, 15), (12, 14), (14, 16), (11, 12), (23, 24), (11, 23), (12, 24),
         (23, 25), (25, 27), (24, 26), (26, 28), (7, 8))
SKELETON_BGR = (0, 255, 0)
RAY_BGR = (0, 0, 255)
PREVIEW_QUALITY = 80
IMAGE_QUALITY = 70  # camera/image: a 640x480 view in tens of KB
PAGE = b"""<!doctype html><title>placemate camera</title><body style="margin:0;background:#111">
<img src="/stream" style="width:100%;height:100vh;object-fit:contain"></body>"""


def table_pixel(p_table: tuple[float, float, float], k: Intrinsics, extrinsic: Extrinsic) -> tuple[int, int] | None:
    """A table-frame point's pixel, or None behind (or almost at) the lens."""
    kx, ky, kz = extrinsic.to_kinect(p_table)
    if kx <= 0.05:
        return None
    return (round(k.fx * -ky / kx + k.cx), round(k.fy * -kz / kx + k.cy))


def annotate(image: np.ndarray, pixels: np.ndarray | None, visibility: np.ndarray | None,
             pointing: Pointing | None, k: Intrinsics, extrinsic: Extrinsic | None) -> np.ndarray:
    """A copy of the frame with the landmarks' skeleton (green) and the pointing ray from its
    origin to its table target (red) drawn; the ray needs the camera's pose on the table."""
    import cv2

    out = image.copy()
    if pixels is not None and visibility is not None:
        for a, b in BONES:
            if visibility[a] > 0.5 and visibility[b] > 0.5:
                pa = (round(float(pixels[a, 0])), round(float(pixels[a, 1])))
                pb = (round(float(pixels[b, 0])), round(float(pixels[b, 1])))
                cv2.line(out, pa, pb, SKELETON_BGR, 2, cv2.LINE_AA)
    if pointing is not None and extrinsic is not None:
        start = table_pixel(pointing.origin, k, extrinsic)
        end = table_pixel((pointing.target[0], pointing.target[1], 0.0), k, extrinsic)
        if start is not None and end is not None:
            cv2.line(out, start, end, RAY_BGR, 3, cv2.LINE_AA)
            cv2.circle(out, end, 8, RAY_BGR, 2, cv2.LINE_AA)
    return out


def next_due(due: float, now: float, period: float) -> float:
    """When the next image is due, one being sent at `now` (due at `due`): a period later,
    keeping the rate on average; after a gap (or at the first) a fresh start, not a burst."""
    return due + period if now - due < period else now + period


def jpeg_of(image: np.ndarray, quality: int) -> bytes:
    import cv2

    ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise RuntimeError("OpenCV failed to encode a JPEG")
    return bytes(jpeg.tobytes())


class Preview:
    """The operator's view over HTTP: the newest drawn frame; `/` a page, `/stream` MJPEG,
    `/frame.jpg` one frame."""

    def __init__(self, bind: str, port: int, log: logging.Logger) -> None:
        from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

        self.jpeg = b""
        self._cond = threading.Condition()
        self._closed = False
        preview = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, format: str, *args: Any) -> None:
                return  # one line per request would drown the process's log

            def do_GET(self) -> None:
                if self.path == "/frame.jpg":
                    jpeg = preview.next_jpeg(b"")
                    self._send(200, "image/jpeg", jpeg)
                elif self.path == "/stream":
                    self.send_response(200)
                    self.send_header("Content-Type", "multipart/x-mixed-replace; boundary=frame")
                    self.end_headers()
                    jpeg = b""
                    try:
                        while not preview._closed:
                            jpeg = preview.next_jpeg(jpeg)
                            self.wfile.write(b"--frame\r\nContent-Type: image/jpeg\r\n\r\n" + jpeg + b"\r\n")
                    except (BrokenPipeError, ConnectionResetError):
                        return
                elif self.path == "/":
                    self._send(200, "text/html", PAGE)
                else:
                    self._send(404, "text/plain", b"not found: try / or /frame.jpg\n")

            def _send(self, code: int, kind: str, body: bytes) -> None:
                self.send_response(code)
                self.send_header("Content-Type", kind)
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

        try:
            self.server = ThreadingHTTPServer((bind, port), Handler)
        except OSError as e:
            raise ConfigError("preview_port", f"cannot listen on {bind}:{port} ({e.strerror})") from None
        self.server.daemon_threads = True
        threading.Thread(target=self.server.serve_forever, name="camera-preview", daemon=True).start()
        log.info("camera preview on http://%s:%d/", bind, port)

    def next_jpeg(self, last: bytes) -> bytes:
        """The newest frame once it differs from `last` (the first one to arrive if none yet)."""
        with self._cond:
            while self.jpeg is last or not self.jpeg:
                if self._closed:
                    return self.jpeg
                self._cond.wait(0.5)
            return self.jpeg

    def put(self, jpeg: bytes) -> None:
        with self._cond:
            self.jpeg = jpeg
            self._cond.notify_all()

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        self.server.shutdown()
        self.server.server_close()


class CameraKinect:
    frame = CAMERA_OPTICAL

    def __init__(self, config: CameraKinectConfig, extrinsic: Extrinsic | None = None,
                 log: logging.Logger | None = None) -> None:
        import cv2

        self.config = config
        self.log = log or logging.getLogger("placemate.kinect.camera")
        self.model = PoseModel(config.min_detection, config.min_tracking)
        self.cap = open_capture(config)
        width = int(self.cap.get(cv2.CAP_PROP_FRAME_WIDTH))
        height = int(self.cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        rate = self.cap.get(cv2.CAP_PROP_FPS)
        self.rate = rate if math.isfinite(rate) and rate > 0 else config.fps
        self.intrinsics = Intrinsics.for_image(config, width, height)
        self.extrinsic = extrinsic
        self.preview = None if not config.preview_port else Preview(config.preview_bind, config.preview_port, self.log)
        self.pointing: Pointing | None = None  # the tracker's latest, drawn on the next frame
        self._image_sink: Callable[[CameraImage], None] | None = None
        self._image_due = 0.0  # time.monotonic() at which the next camera/image is due
        self.captured = 0
        self.dropped = 0
        self.no_person = 0
        self.images = 0
        self.images_too_big = 0
        self._stop = threading.Event()
        self._slot: tuple[float, np.ndarray] | None = None
        self._cond = threading.Condition()
        self._ended = False
        self._threads: list[threading.Thread] = []
        source = config.video or f"camera {config.device}"
        self.log.info("%s: %dx%d at %.1f frames/s; fx %.1f fy %.1f cx %.1f cy %.1f", source, width, height,
                      self.rate, self.intrinsics.fx, self.intrinsics.fy, self.intrinsics.cx, self.intrinsics.cy)

    def counts(self) -> dict[str, int]:
        return {"camera_frames": self.captured, "camera_dropped": self.dropped, "camera_no_person": self.no_person,
                "camera_images": self.images, "camera_images_too_big": self.images_too_big}

    def send_images(self, sink: Callable[[CameraImage], None]) -> None:
        """Hand the drawn view to `sink` (on the model's thread) `image_rate` times a second."""
        if self.config.image_rate > 0:
            self._image_sink = sink

    def start(self, on_frame: Callable[[KinectFrame], None]) -> None:
        self._threads = [
            threading.Thread(target=self._read, name="camera-read", daemon=True),
            threading.Thread(target=self._track, args=(on_frame,), name="camera-pose", daemon=True),
        ]
        for th in self._threads:
            th.start()

    def _read(self) -> None:
        import cv2

        video = bool(self.config.video)
        paced = not video or self.config.realtime
        index = 0  # frames read from a video file, over every pass
        start = time.monotonic()
        while not self._stop.is_set():
            ok, image = self.cap.read()
            if not ok:
                if video and self.config.loop and index > 0:
                    self.cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
                    continue
                break
            t = index / self.rate if video else time.monotonic()
            if video and self.config.realtime:
                wait = start + t - time.monotonic()
                if wait > 0 and self._stop.wait(wait):
                    break
            index += 1
            with self._cond:
                if not paced:  # every frame of the file: wait for the model to take the last one
                    while self._slot is not None and not self._stop.is_set():
                        self._cond.wait(0.1)
                    if self._stop.is_set():
                        break
                if self._slot is not None:
                    self.dropped += 1
                self._slot = (t, image)
                self.captured += 1
                self._cond.notify_all()
        with self._cond:
            self._ended = True
            self._cond.notify_all()

    def _track(self, on_frame: Callable[[KinectFrame], None]) -> None:
        while not self._stop.is_set():
            with self._cond:
                while self._slot is None and not self._ended and not self._stop.is_set():
                    self._cond.wait(0.1)
                if self._slot is None:
                    break
                t, image = self._slot
                self._slot = None
                self._cond.notify_all()
            found = self.model.landmarks(image)
            skeleton = None if found is None else landmarks_to_joints(*found, self.intrinsics)
            self._draw(image, found)
            if skeleton is None:
                self.no_person += 1
                continue
            on_frame(KinectFrame(t, 1, skeleton[0], skeleton[1]))
        if self._stop.is_set():
            return
        if self.config.video:
            self.log.info("video finished: %d frames, %d dropped, %d without a person",
                          self.captured, self.dropped, self.no_person)
        else:
            self.log.warning("camera %d stopped giving frames after %d (unplugged?)", self.config.device,
                             self.captured)

    def _draw(self, image: np.ndarray, found: tuple[np.ndarray, np.ndarray, np.ndarray] | None) -> None:
        """The frame with what the tracker made of it, to the preview and, when one is due,
        as a camera/image (scaled down to `image_width`)."""
        now = time.monotonic()
        image_due = self._image_sink is not None and now >= self._image_due
        if self.preview is None and not image_due:
            return
        pixels, visibility = (found[1], found[2]) if found is not None else (None, None)
        drawn = annotate(image, pixels, visibility, self.pointing, self.intrinsics, self.extrinsic)
        if self.preview is not None:
            self.preview.put(jpeg_of(drawn, PREVIEW_QUALITY))
        if image_due and self._image_sink is not None:
            self._image_due = next_due(self._image_due, now, 1.0 / self.config.image_rate)
            self._send_image(drawn)

    def _send_image(self, drawn: np.ndarray) -> None:
        import cv2

        h, w = drawn.shape[:2]
        if w > self.config.image_width:
            h, w = max(1, round(h * self.config.image_width / w)), self.config.image_width
            drawn = cv2.resize(drawn, (w, h), interpolation=cv2.INTER_AREA)
        jpeg = jpeg_of(drawn, IMAGE_QUALITY)
        if len(jpeg) > MAX_JPEG:  # a very detailed view at a large image_width
            if self.images_too_big == 0:
                self.log.warning("camera/image: a %dx%d view is %d bytes, over the %d-byte limit: not sent "
                                 "(lower image_width)", w, h, len(jpeg), MAX_JPEG)
            self.images_too_big += 1
            return
        assert self._image_sink is not None
        self._image_sink(CameraImage(width=w, height=h, jpeg=jpeg))
        self.images += 1

    def show_pointing(self, pointing: Pointing | None) -> None:
        self.pointing = pointing

    def close(self) -> None:
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        for th in self._threads:
            th.join(timeout=5.0)
        if self.preview is not None:
            self.preview.close()
        self.cap.release()
        self.model.close()
