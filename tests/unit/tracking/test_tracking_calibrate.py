"""`placemate calibrate`: ArUco markers rendered at known poses into a real photograph are
solved to the true camera pose; missing, doubled and wrong-dictionary markers are clear
errors; the result goes into a deploy file that still parses."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from placemate.processes.tracking.calibrate import CalibrationError, calibrate, camera_matrix
from placemate.runtime.config import load_deploy
from placemate.runtime.geometry import Extrinsic, rotation_rpy

pytestmark = pytest.mark.timeout(60)

REPO = Path(__file__).resolve().parents[3]
PHOTO = REPO / "tests" / "data" / "calibration" / "grace_hopper.jpg"
SIZE = (1280, 960)
K = camera_matrix(1108.5, 1108.5, 640.0, 480.0)  # 60 degrees across 1280 pixels


def background() -> np.ndarray:
    return cv2.resize(cv2.imread(str(PHOTO)), SIZE)


def to_pixels(points_table: np.ndarray, camera: Extrinsic) -> np.ndarray:
    """Table-frame points through the camera: Kinect frame (x along the lens, y left, z up),
    then optical (x right, y down, z along the lens), then the pinhole."""
    out = []
    for p in points_table:
        kx, ky, kz = camera.to_kinect(p)
        x, y, z = -ky, -kz, kx
        out.append((K[0, 0] * x / z + K[0, 2], K[1, 1] * y / z + K[1, 2]))
    return np.array(out)


def render(image: np.ndarray, camera: Extrinsic, xy: tuple[float, float], yaw_deg: float, side: float,
           dictionary: int = cv2.aruco.DICT_4X4_50, marker_id: int = 7) -> np.ndarray:
    """`image` with a printed marker (side `side` metres, a white margin of a quarter side
    around it) lying on the table at `xy`, its x axis `yaw_deg` from the table's +x."""
    px = 400
    marker = cv2.aruco.generateImageMarker(cv2.aruco.getPredefinedDictionary(dictionary), marker_id, px)
    pad = px // 4
    printed = cv2.copyMakeBorder(marker, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=255)
    half = side / 2 * (px + 2 * pad) / px
    r = np.array(rotation_rpy(0.0, 0.0, math.radians(yaw_deg)))
    corners_marker = np.array([[-half, half, 0.0], [half, half, 0.0], [half, -half, 0.0], [-half, -half, 0.0]])
    corners_table = (r @ corners_marker.T).T + np.array([xy[0], xy[1], 0.0])
    n = printed.shape[0]
    src = np.array([[0, 0], [n, 0], [n, n], [0, n]], dtype=np.float64)
    h = cv2.getPerspectiveTransform(src.astype(np.float32), to_pixels(corners_table, camera).astype(np.float32))
    warped = cv2.warpPerspective(cv2.cvtColor(printed, cv2.COLOR_GRAY2BGR), h, SIZE, flags=cv2.INTER_LINEAR)
    mask = cv2.warpPerspective(np.full((n, n), 255, np.uint8), h, SIZE, flags=cv2.INTER_LINEAR)
    alpha = (mask.astype(np.float64) / 255.0)[:, :, None]
    return np.asarray(np.round(image * (1 - alpha) + warped * alpha), dtype=np.uint8)


def rotation_error_deg(a: Extrinsic, b: Extrinsic) -> float:
    r = np.array(a.rotation).T @ np.array(b.rotation)
    return math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(r) - 1) / 2))))


POSES = [
    # camera xyz, rpy (table frame); marker xy, yaw (degrees), side (m)
    ((-0.20, 0.94, 0.50), (0.0, 0.45, 0.0), (0.35, 0.90), 0.0, 0.15),
    ((-0.25, 0.60, 0.60), (0.02, 0.55, 0.25), (0.40, 0.75), 30.0, 0.15),
    ((-0.10, 1.30, 0.45), (-0.03, 0.50, -0.30), (0.45, 1.05), -60.0, 0.12),
]


@pytest.mark.parametrize(("xyz", "rpy", "marker_xy", "yaw", "side"), POSES)
def test_rendered_markers_solve_within_1cm_and_1_degree(
    xyz: tuple[float, float, float], rpy: tuple[float, float, float], marker_xy: tuple[float, float],
    yaw: float, side: float,
) -> None:
    truth = Extrinsic.from_pose(xyz, rpy)
    image = render(background(), truth, marker_xy, yaw, side)
    cal = calibrate(image, K, side, marker_xy, yaw)
    found = Extrinsic.from_pose(cal.xyz, cal.rpy)
    assert cal.marker_id == 7 and cal.reprojection_px < 0.5
    assert math.dist(cal.xyz, xyz) < 0.01, (cal.xyz, xyz)
    assert rotation_error_deg(found, truth) < 1.0


def test_no_marker_two_copies_and_the_wrong_dictionary_are_clear_errors() -> None:
    camera = Extrinsic.from_pose((-0.2, 0.94, 0.5), (0.0, 0.45, 0.0))
    with pytest.raises(CalibrationError, match="no ArUco marker of DICT_4X4_50 in the image"):
        calibrate(background(), K, 0.15, (0.35, 0.9))
    twice = render(render(background(), camera, (0.45, 0.72), 0.0, 0.10), camera, (0.45, 1.16), 0.0, 0.10)
    with pytest.raises(CalibrationError, match="marker 7 appears 2 times"):
        calibrate(twice, K, 0.10, (0.45, 0.72))
    other = render(background(), camera, (0.35, 0.9), 0.0, 0.15, dictionary=cv2.aruco.DICT_6X6_250, marker_id=3)
    with pytest.raises(CalibrationError, match=r"no marker of DICT_4X4_50 .* DICT_6X6_1000 \(id 3\)"):
        calibrate(other, K, 0.15, (0.35, 0.9))
    with pytest.raises(CalibrationError, match="marker-size"):
        calibrate(other, K, 0.0, (0.35, 0.9))


def test_the_cli_writes_the_extrinsic_into_the_deploy_file_and_a_picture(tmp_path: Path) -> None:
    from placemate.processes.tracking.calibrate import cli

    deploy = tmp_path / "camera.toml"
    shutil.copy(REPO / "deploy" / "camera.toml", deploy)
    # The deploy file's intrinsics are zeros: a 60 degree view, as K above at 1280x960.
    truth = Extrinsic.from_pose((-0.2, 0.94, 0.5), (0.0, 0.45, 0.0))
    photo = tmp_path / "view.png"
    cv2.imwrite(str(photo), render(background(), truth, (0.35, 0.9), 0.0, 0.15))
    out = tmp_path / "calib.png"
    code = cli([str(photo), "--marker-size", "0.15", "--marker-xy", "0.35", "0.9", "--deploy", str(deploy),
                "--write", "--out", str(out)])
    assert code == 0
    tracking = load_deploy(str(deploy)).processes["tracking"].options
    assert math.dist(tracking.sensor_xyz, (-0.2, 0.94, 0.5)) < 0.01
    assert abs(tracking.sensor_rpy[1] - 0.45) < math.radians(1.0)
    picture = cv2.imread(str(out))
    assert picture is not None and picture.shape[:2] == (SIZE[1], SIZE[0])
    text = deploy.read_text()
    assert text.count("sensor_xyz") == 1 and "[processes.speech]" in text


def test_the_live_view_uses_the_first_frame_that_shows_the_marker(tmp_path: Path,
                                                                capsys: pytest.CaptureFixture[str]) -> None:
    """A video stands in for the camera (both are OpenCV captures): frames without the
    marker (someone walks past) are skipped, the first that shows it is solved."""
    from placemate.processes.tracking.calibrate import cli

    truth = Extrinsic.from_pose((-0.2, 0.94, 0.5), (0.0, 0.45, 0.0))
    video = tmp_path / "live.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, SIZE)
    for frame in [background()] * 3 + [render(background(), truth, (0.35, 0.9), 0.0, 0.15)] * 2:
        writer.write(frame)
    writer.release()
    deploy = tmp_path / "camera.toml"
    shutil.copy(REPO / "deploy" / "camera.toml", deploy)
    assert cli([str(video), "--marker-size", "0.15", "--marker-xy", "0.35", "0.9", "--deploy", str(deploy),
                "--write"]) == 0
    tracking = load_deploy(str(deploy)).processes["tracking"].options
    assert math.dist(tracking.sensor_xyz, (-0.2, 0.94, 0.5)) < 0.01
    empty = tmp_path / "empty.avi"
    writer = cv2.VideoWriter(str(empty), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, SIZE)
    for frame in [background()] * 3:
        writer.write(frame)
    writer.release()
    capsys.readouterr()
    assert cli([str(empty), "--marker-size", "0.15", "--marker-xy", "0.35", "0.9"]) == 2
    assert "no usable frame" in capsys.readouterr().err
    assert cli(["7", "--marker-size", "0.15", "--marker-xy", "0.35", "0.9"]) == 2
    assert "cannot open camera 7" in capsys.readouterr().err


def test_a_bad_image_path_exits_2_naming_the_image(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from placemate.processes.tracking.calibrate import cli

    assert cli([str(tmp_path / "none.png"), "--marker-size", "0.1", "--marker-xy", "0.3", "0.6"]) == 2
    assert "image: cannot read" in capsys.readouterr().err


MARKER_PHOTO = REPO / "tests" / "data" / "markers" / "apriltag_36h11_id52.jpg"  # README.md beside it


def test_a_real_photograph_of_a_marker_is_detected_with_its_id_and_dictionary(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from placemate.processes.tracking.calibrate import cli, detect_marker

    photo = cv2.imread(str(MARKER_PHOTO))
    assert photo is not None and photo.shape == (720, 1280, 3)
    corners, marker_id = detect_marker(photo, "DICT_APRILTAG_36h11", None)
    assert marker_id == 52
    # The cube on the right of the picture: a marker about 100 px across, well inside the frame.
    xs, ys = corners[:, 0], corners[:, 1]
    assert 1050 < xs.min() < xs.max() < 1260 and 300 < ys.min() < ys.max() < 600
    assert 80 < xs.max() - xs.min() < 140 and 140 < ys.max() - ys.min() < 200
    # Asked for the default dictionary, the error names the one the photograph shows.
    with pytest.raises(CalibrationError, match=r"no marker of DICT_4X4_50 .* DICT_APRILTAG_36h11 \(id 52\)"):
        detect_marker(photo, "DICT_4X4_50", None)
    assert cli([str(MARKER_PHOTO), "--marker-size", "0.1", "--marker-xy", "0.3", "0.6",
                "--dictionary", "DICT_APRILTAG_36h11"]) == 0
    out = capsys.readouterr().out
    assert "marker 52 (DICT_APRILTAG_36h11): reprojection error" in out
    error_px = float(out.split("reprojection error ")[1].split(" px")[0])
    # The four corners agree with one pose to a few pixels, even through a nominal 60 degree
    # view rather than this webcam's own intrinsics (1.4 px measured).
    assert error_px < 3.0
