"""The tracking process with the `camera` driver on a real bus: a real video of a person
through MediaPipe Pose gives a skeleton message per frame, and the driver's counts reach
`stats/tracking`."""

from __future__ import annotations

import urllib.request

import cv2
import numpy as np
import pytest

from placemate.runtime.messages import Skeleton
from tests.support.dancer import dancer_video
from tests.support.harness import System, free_port

pytestmark = pytest.mark.timeout(120)


def test_camera_driver_publishes_skeletons_from_a_real_video(system: System) -> None:
    video = dancer_video()
    system.deploy["processes"]["tracking"] = {"driver": "camera", "video": str(video), "realtime": False}
    system.start("tracking")
    system.open()
    skeletons = system.inbox(Skeleton)
    system.wait_alive("tracking", timeout=60)
    skeletons.get(timeout=90, start=29)
    sk = skeletons.items[-1][0]
    assert sk.user == 1 and len(sk.joints) == 15
    # In the Kinect frame: the person a few metres in front, the head above the feet.
    assert 1.0 < sk.joints["torso"][0] < 6.0
    assert sk.joints["head"][2] > sk.joints["left_foot"][2] + 1.0
    stats = system.stats("tracking")
    assert stats["rejected_total"] == 0 and stats["camera_dropped"] == 0
    assert stats["camera_frames"] >= 30 and stats["camera_no_person"] <= 0.05 * stats["camera_frames"]


def test_a_missing_video_stops_the_process_with_a_clear_error(system: System) -> None:
    system.deploy["processes"]["tracking"] = {"driver": "camera", "video": "/nonexistent/clip.avi"}
    p = system.start("tracking")
    assert p.wait(timeout=60) == 2
    assert "video: no such video file: /nonexistent/clip.avi" in system.log_tail("tracking")


def test_the_preview_shows_the_camera_image_with_the_skeleton_drawn(system: System) -> None:
    port = free_port()
    system.deploy["processes"]["tracking"] = {"driver": "camera", "video": str(dancer_video()),
                                              "realtime": False, "loop": True, "preview_port": port}
    system.start("tracking")
    system.open()
    skeletons = system.inbox(Skeleton)
    system.wait_alive("tracking", timeout=60)
    skeletons.get(timeout=60, start=4)
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/frame.jpg", timeout=10) as r:
        assert r.headers["Content-Type"] == "image/jpeg"
        image = cv2.imdecode(np.frombuffer(r.read(), np.uint8), cv2.IMREAD_COLOR)
    assert image.shape == (496, 518, 3)  # the clip's own size
    b, g, r_ = (image[:, :, i].astype(int) for i in range(3))
    assert np.count_nonzero((g > 200) & (r_ < 90) & (b < 90)) > 100  # the green skeleton
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10) as page:
        assert b'src="/stream"' in page.read()
