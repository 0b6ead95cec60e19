"""The robot's screen shows what the camera sees: the tracking process's camera driver on a
real video of a person puts its view on `camera/image`, and the face process's web screen
carries it in its corner with the skeleton drawn."""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any
from urllib.request import urlopen

import cv2
import numpy as np
import pytest

from placemate.processes.face.compose import Composer
from placemate.runtime.messages import CameraImage
from tests.support.dancer import dancer_video
from tests.support.harness import System, free_port

pytestmark = pytest.mark.timeout(180)


def green(image: np.ndarray) -> np.ndarray:
    """Where the image shows the skeleton's colour (pure green, blurred a little by JPEG)."""
    b, g, r = (image[:, :, i].astype(int) for i in range(3))
    return (g > 170) & (r < 110) & (b < 110)


def wait_status(url: str, pred: Callable[[dict[str, Any]], bool], timeout: float) -> dict[str, Any]:
    """The first status on the page's event stream that satisfies `pred`."""
    with urlopen(url, timeout=timeout) as events:
        for line in events:
            if line.startswith(b"data: "):
                status: dict[str, Any] = json.loads(line[6:])
                if pred(status):
                    return status
    raise AssertionError("the event stream ended")


def test_the_face_screen_shows_the_camera_view_with_the_skeleton_drawn(system: System) -> None:
    port = free_port()
    system.deploy["processes"]["tracking"] = {"driver": "camera", "video": str(dancer_video()),
                                              "realtime": False, "loop": True, "image_rate": 10.0}
    system.deploy["processes"]["face"] = {"driver": "web", "port": port, "camera": True, "warm": False}
    system.start("tracking")
    system.start("face")
    system.open()
    images = system.inbox(CameraImage)
    system.wait_alive("tracking", timeout=60)
    system.wait_alive("face")
    view = images.get(timeout=90, start=2)
    assert (view.width, view.height) == (518, 496)  # the clip's own size, under image_width
    on_bus = cv2.imdecode(np.frombuffer(view.jpeg, np.uint8), cv2.IMREAD_COLOR)
    assert np.count_nonzero(green(on_bus)) > 300  # the skeleton, drawn by the tracking process

    wait_status(f"http://127.0.0.1:{port}/events", lambda s: s.get("camera_images", 0) >= 3, timeout=60)
    with urlopen(f"http://127.0.0.1:{port}/frame.jpg", timeout=10) as r:
        screen = cv2.imdecode(np.frombuffer(r.read(), np.uint8), cv2.IMREAD_COLOR)
    assert screen.shape == (600, 1024, 3)
    x, y, w, h = Composer().camera_box((518, 496))
    mask = green(screen)
    inset = mask[y:y + h, x:x + w]
    # In the camera view's corner (the clip's backdrop is blue), the green skeleton of a
    # standing person: lines over a tall, narrow figure, as in the view on the bus.
    assert np.count_nonzero(inset) > 100
    rows, cols = np.flatnonzero(inset.any(axis=1)), np.flatnonzero(inset.any(axis=0))
    assert rows[-1] - rows[0] > 0.3 * h and rows[-1] - rows[0] > cols[-1] - cols[0]
    assert np.count_nonzero(inset) < 0.2 * w * h  # lines, not a filled area
    stats = system.stats("face")
    assert stats["rejected_total"] == 0
    tracking = system.stats("tracking")
    assert tracking["camera_images"] >= 3 and tracking["camera_images_too_big"] == 0


def test_a_camera_image_that_does_not_decode_is_rejected_and_a_good_one_is_shown(system: System) -> None:
    port = free_port()
    system.deploy["processes"]["face"] = {"driver": "web", "port": port, "camera": True, "warm": False,
                                          "camera_sources": ["test"]}  # the test plays the tracking process
    system.start("face")
    system.open()
    system.wait_alive("face")
    photo = np.zeros((240, 320, 3), np.uint8)
    photo[:, :, 0] = 255  # all blue, the face's screen has no blue of its own
    ok, jpeg = cv2.imencode(".jpg", photo)
    assert ok
    # The bad one first: once the good one shows, the face's loop has handled both.
    system.publish(CameraImage(width=320, height=240, jpeg=b"\xff\xd8" + b"not a picture" * 10))
    system.publish(CameraImage(width=320, height=240, jpeg=jpeg.tobytes()))
    wait_status(f"http://127.0.0.1:{port}/events", lambda s: s.get("camera_images", 0) >= 1, timeout=30)
    stats = system.stats("face")
    assert stats["rejected"] == {"camera/image from test": 1}
    assert "jpeg: not a JPEG of the message's 320x240 pixels" in system.log_tail("face")
    with urlopen(f"http://127.0.0.1:{port}/frame.jpg", timeout=10) as r:
        screen = cv2.imdecode(np.frombuffer(r.read(), np.uint8), cv2.IMREAD_COLOR)
    x, y, w, h = Composer().camera_box((320, 240))
    inset = screen[y + 2:y + h - 2, x + 2:x + w - 2].astype(int)
    assert (inset[:, :, 0] > 200).all() and (inset[:, :, 2] < 60).all()  # the good image, still shown
