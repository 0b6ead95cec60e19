"""The camera view on the robot's screen and in Foxglove, and the `camera/image` message's
checks (no bus)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from placemate.processes.face.compose import CAMERA_MARGIN, SCREEN, Composer
from placemate.processes.face.main import FaceOptions
from placemate.processes.face.state import DisplayState
from placemate.runtime.messages import CameraImage, Header, MessageError, decode, encode, from_plain
from tests.support.beliefs import scene

pytestmark = pytest.mark.timeout(30)


@pytest.mark.parametrize("mode", ["HF", "H", "none"])
@pytest.mark.parametrize("size", [(518, 496), (640, 480), (320, 720)])
def test_the_camera_view_sits_in_the_bottom_right_corner_and_nothing_else_changes(
    mode: str, size: tuple[int, int],
) -> None:
    composer = Composer()
    state = DisplayState(scene(), mode=mode)
    camera = np.zeros((size[1], size[0], 3), np.uint8)
    camera[:, :, 0] = 255  # blue
    without, _ = composer.render(state, 0.0)
    with_view, _ = composer.render(state, 0.0, camera)
    x, y, w, h = composer.camera_box(size)
    assert x + w == SCREEN[0] - CAMERA_MARGIN and w <= 256 and h <= (SCREEN[1] - 32) // 2
    assert abs(w / h - size[0] / size[1]) < 0.02  # the image's aspect kept
    assert (with_view[y:y + h, x:x + w] == (255, 0, 0)).all()
    changed = np.any(with_view != without, axis=2)
    changed[y - 1:y + h + 1, x - 1:x + w + 1] = False  # the view and its frame
    assert not changed.any()


def test_a_camera_image_is_a_bounded_jpeg() -> None:
    header = Header(stamp=1.0, src="tracking", seq=0)
    ok, jpeg = cv2.imencode(".jpg", np.zeros((48, 64, 3), np.uint8))
    assert ok
    good = CameraImage(64, 48, jpeg.tobytes())
    assert decode(CameraImage, encode(good, header))[1] == good
    for bad, field in [(CameraImage(64, 48, b"\x89PNG not a jpeg"), "jpeg"),
                       (CameraImage(64, 48, b"\xff\xd8" + bytes(300 << 10)), "jpeg"),
                       (CameraImage(0, 48, jpeg.tobytes()), "width")]:
        with pytest.raises(MessageError) as e:
            decode(CameraImage, encode(bad, header))
        assert e.value.field == field
    with pytest.raises(MessageError, match="jpeg: a JPEG in JSON is a base64 string"):
        from_plain(CameraImage, {"width": 64, "height": 48, "jpeg": "not base64!"})


def test_foxglove_shows_the_camera_view_as_it_came() -> None:
    """Recorded with the Foxglove channels and decoded with the channel's own schema."""
    import io

    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    from placemate.runtime.foxglove_channels import CAMERA_TOPIC, FoxgloveView, Frames
    from placemate.runtime.recording import Recorder

    ok, jpeg = cv2.imencode(".jpg", np.zeros((48, 64, 3), np.uint8))
    assert ok
    out = io.BytesIO()
    rec = Recorder(out, "ns", FoxgloveView(scene(), Frames((1.9, 0.94, 0.6), (0.0, 0.3, 0.0), (-0.25, 0.94, -0.1))))
    rec.add("ns/camera/image", encode(CameraImage(64, 48, jpeg.tobytes()), Header(stamp=12.5, src="tracking", seq=3)))
    rec.finish()
    decoded = [DecoderFactory().decoder_for("protobuf", schema)(message.data)  # type: ignore[misc]
               for schema, channel, message in make_reader(io.BytesIO(out.getvalue())).iter_messages()
               if channel.topic == CAMERA_TOPIC]
    assert len(decoded) == 1
    assert decoded[0].data == jpeg.tobytes() and decoded[0].format == "jpeg" and decoded[0].timestamp.seconds == 12


def test_bad_camera_sources_are_named() -> None:
    with pytest.raises(ValueError, match="camera_sources"):
        FaceOptions(camera=True, camera_sources=("",))
