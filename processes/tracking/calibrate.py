"""`placemate calibrate IMAGE`: the camera's pose in the table frame from one ArUco marker.

The marker (printed, of known side length) lies flat on the table top at a known place:
its centre at `marker_xy` in the table frame and its x axis (along its top edge, as printed)
turned `marker_yaw` degrees from the table's +x. OpenCV finds its four corners, solvePnP
(IPPE for a square) gives its pose in the camera, and that chain gives the camera's pose in
the table frame as the tracking options `sensor_xyz` and `sensor_rpy` (of the Kinect-frame
axes the camera driver reports in: x along the lens, y left, z up).
"""

from __future__ import annotations

import argparse
import math
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from placemate.runtime.geometry import Extrinsic, rotation_rpy

DICTIONARIES = ("DICT_4X4_50", "DICT_4X4_1000", "DICT_5X5_1000", "DICT_6X6_1000", "DICT_7X7_1000",
                "DICT_ARUCO_ORIGINAL", "DICT_APRILTAG_36h11")
# Kinect-frame axes -> camera optical axes: optical x = -y, y = -z, z = x.
KINECT_TO_OPTICAL = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


class CalibrationError(ValueError):
    """The image or the arguments do not give a pose; the message says why and what to do."""


@dataclass(frozen=True)
class Calibration:
    xyz: tuple[float, float, float]  # sensor_xyz
    rpy: tuple[float, float, float]  # sensor_rpy, radians
    reprojection_px: float  # RMS over the four corners
    corners: np.ndarray  # (4, 2) pixels, as detected
    marker_id: int


def _detector(name: str) -> Any:
    import cv2

    if not hasattr(cv2.aruco, name):
        raise CalibrationError(f"dictionary: no ArUco dictionary {name!r}; e.g. {', '.join(DICTIONARIES)}")
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    return cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name)), params)


def detect_marker(image: np.ndarray, dictionary: str, marker_id: int | None) -> tuple[np.ndarray, int]:
    """The corners (4, 2) and id of the one marker to use, or a CalibrationError."""
    import cv2

    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    corners, ids, _ = _detector(dictionary).detectMarkers(gray)
    found = [] if ids is None else [int(i) for i in ids.ravel()]
    if not found:
        others = []
        for name in DICTIONARIES:
            if name != dictionary:
                _, other_ids, _ = _detector(name).detectMarkers(gray)
                if other_ids is not None and len(other_ids) > 0:
                    others.append(f"{name} (id {', '.join(str(int(i)) for i in other_ids.ravel())})")
        if others:
            raise CalibrationError(f"no marker of {dictionary} in the image, but markers of {'; '.join(others)}: "
                                   "pass --dictionary with the one that was printed")
        raise CalibrationError(f"no ArUco marker of {dictionary} in the image: is the whole marker in view, "
                               "lit evenly, with its white border?")
    wanted = marker_id if marker_id is not None else (found[0] if len(set(found)) == 1 else None)
    if wanted is None:
        raise CalibrationError(f"several markers in the image (ids {sorted(set(found))}): pass --marker-id")
    matches = [i for i, mid in enumerate(found) if mid == wanted]
    if not matches:
        raise CalibrationError(f"marker-id: no marker {wanted} in the image; it shows ids {sorted(set(found))}")
    if len(matches) > 1:
        raise CalibrationError(f"marker {wanted} appears {len(matches)} times in the image: "
                               "leave one copy in view, or use markers with different ids")
    return np.asarray(corners[matches[0]], dtype=np.float64).reshape(4, 2), wanted


def camera_matrix(fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def marker_points(size: float) -> np.ndarray:
    """The corners in the marker's frame, in ArUco's order (top-left, clockwise)."""
    h = size / 2
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


def rpy_of(r: np.ndarray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) with R = Rz(yaw) Ry(pitch) Rx(roll), as geometry.rotation_rpy."""
    pitch = math.asin(max(-1.0, min(1.0, -float(r[2, 0]))))
    return (math.atan2(float(r[2, 1]), float(r[2, 2])), pitch, math.atan2(float(r[1, 0]), float(r[0, 0])))


def calibrate(image: np.ndarray, k: np.ndarray, size: float, marker_xy: tuple[float, float],
              marker_yaw_deg: float = 0.0, dictionary: str = "DICT_4X4_50", marker_id: int | None = None,
              ) -> Calibration:
    import cv2

    if not size > 0:
        raise CalibrationError(f"marker-size: the printed marker's side in metres (> 0), got {size}")
    corners, found_id = detect_marker(image, dictionary, marker_id)
    obj = marker_points(size)
    ok, rvec, tvec = cv2.solvePnP(obj, corners, k, None, flags=cv2.SOLVEPNP_IPPE_SQUARE)
    if not ok:
        raise CalibrationError("the marker's corners do not give a pose (is it flat and square?)")
    projected, _ = cv2.projectPoints(obj, rvec, tvec, k, None)
    error = float(np.sqrt(np.mean(np.sum((projected.reshape(4, 2) - corners) ** 2, axis=1))))
    r_cm, _ = cv2.Rodrigues(rvec)  # marker -> camera optical
    r_tm = np.array(rotation_rpy(0.0, 0.0, math.radians(marker_yaw_deg)))  # marker -> table
    r_tc = r_tm @ r_cm.T  # camera optical -> table
    r = r_tc @ KINECT_TO_OPTICAL
    t = np.array([marker_xy[0], marker_xy[1], 0.0]) - r_tc @ tvec.ravel()
    xyz = (float(t[0]), float(t[1]), float(t[2]))
    return Calibration(xyz, rpy_of(r), error, corners, found_id)


def project_table(points: np.ndarray, ext: Extrinsic, k: np.ndarray) -> np.ndarray | None:
    """Table-frame points (n, 3) in pixels (n, 2); None if any lies behind the camera."""
    rot = np.array(ext.rotation)
    optical = (KINECT_TO_OPTICAL @ (rot.T @ (points - np.array(ext.translation)).T)).T
    if not (optical[:, 2] > 0.05).all():
        return None
    uvw = (k @ optical.T).T
    return np.asarray(uvw[:, :2] / uvw[:, 2:3])


def draw(image: np.ndarray, cal: Calibration, k: np.ndarray, table: tuple[float, float],
         grid: tuple[int, int]) -> np.ndarray:
    """The image with the detected marker (green) and the table's outline (red) and grid
    cells (yellow) projected through the calibration."""
    import cv2

    out = image.copy() if image.ndim == 3 else cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    ext = Extrinsic.from_pose(cal.xyz, cal.rpy)

    def line(a: tuple[float, float], b: tuple[float, float], colour: tuple[int, int, int], width: int) -> None:
        pts = np.array([[a[0] + (b[0] - a[0]) * s, a[1] + (b[1] - a[1]) * s, 0.0] for s in np.linspace(0, 1, 20)])
        px = project_table(pts, ext, k)
        if px is not None:
            cv2.polylines(out, [np.round(px).astype(np.int32)], False, colour, width, cv2.LINE_AA)

    tx, ty = table
    for i in range(1, grid[0]):
        line((tx * i / grid[0], 0.0), (tx * i / grid[0], ty), (0, 220, 255), 1)
    for j in range(1, grid[1]):
        line((0.0, ty * j / grid[1]), (tx, ty * j / grid[1]), (0, 220, 255), 1)
    for a, b in (((0, 0), (tx, 0)), ((tx, 0), (tx, ty)), ((tx, ty), (0, ty)), ((0, ty), (0, 0))):
        line((float(a[0]), float(a[1])), (float(b[0]), float(b[1])), (0, 0, 255), 2)
    cv2.polylines(out, [np.round(cal.corners).astype(np.int32)], True, (0, 255, 0), 2, cv2.LINE_AA)
    cv2.putText(out, f"marker {cal.marker_id}: reprojection {cal.reprojection_px:.2f} px", (10, 24),
                cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 255, 0), 2, cv2.LINE_AA)
    return out


def write_extrinsic(deploy_path: Path, cal: Calibration) -> None:
    """Set `sensor_xyz` and `sensor_rpy` in the file's [processes.tracking] table (added if
    absent), keeping every other line; the result is parsed before it replaces the file."""
    from placemate.runtime.config import parse_deploy

    text = deploy_path.read_text()
    lines = text.splitlines()
    try:
        start = next(i for i, s in enumerate(lines) if s.strip() == "[processes.tracking]")
    except StopIteration:
        raise CalibrationError(f"deploy: {deploy_path} has no [processes.tracking] table") from None
    end = next((i for i in range(start + 1, len(lines)) if lines[i].lstrip().startswith("[")), len(lines))
    values = {"sensor_xyz": [round(v, 4) for v in cal.xyz], "sensor_rpy": [round(v, 5) for v in cal.rpy]}
    body = [s for s in lines[start + 1:end] if not re.match(r"\s*(sensor_xyz|sensor_rpy)\s*=", s)]
    while body and not body[-1].strip():
        body.pop()
    body += [f"{key} = [{', '.join(str(v) for v in vals)}]" for key, vals in values.items()]
    new = lines[:start + 1] + body + ([""] if end < len(lines) else []) + lines[end:]
    new_text = "\n".join(new) + "\n"
    import tomllib

    parse_deploy(tomllib.loads(new_text))  # a ConfigError here leaves the file as it was
    deploy_path.write_text(new_text)


VIDEO_SUFFIXES = (".avi", ".mp4", ".mkv", ".mov", ".webm", ".mjpg")
LIVE_FRAMES = 150  # frames read from a camera or video for one with the marker (5 s at 30/s)


def live_frame(source: str, dictionary: str, marker_id: int | None, frames: int = LIVE_FRAMES) -> np.ndarray:
    """The first frame of a camera (its index) or a video file in which the marker is
    found; a CalibrationError saying why there is none (the last frame's reason)."""
    import cv2

    cap = cv2.VideoCapture(int(source) if source.isdigit() else source)
    try:
        if not cap.isOpened():
            what = f"camera {source}" if source.isdigit() else source
            raise CalibrationError(f"image: cannot open {what} (no such camera, or a video OpenCV cannot read)")
        why = "no frame"
        for _ in range(frames):
            ok, frame = cap.read()
            if not ok:
                break
            try:
                detect_marker(frame, dictionary, marker_id)
            except CalibrationError as e:
                why = str(e)
                continue
            return np.asarray(frame)
        raise CalibrationError(f"image: no usable frame of {source} within {frames} frames: {why}")
    finally:
        cap.release()


def cli(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="placemate calibrate", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("image", help="a photograph from the camera at its capture resolution, or the live view: "
                    "a camera index (0) or a video file, of which the first frame showing the marker is used")
    ap.add_argument("--marker-size", type=float, required=True, help="the printed marker's side, metres")
    ap.add_argument("--marker-xy", type=float, nargs=2, required=True, metavar=("X", "Y"),
                    help="the marker's centre in the table frame, metres")
    ap.add_argument("--marker-yaw", type=float, default=0.0, help="its x axis from the table's +x, degrees")
    ap.add_argument("--marker-id", type=int, default=None, help="which marker, if several are in view")
    ap.add_argument("--dictionary", default="DICT_4X4_50", help="the ArUco dictionary it was printed from")
    ap.add_argument("--deploy", default="", help="take the intrinsics and table from this deploy file")
    ap.add_argument("--write", action="store_true", help="write sensor_xyz and sensor_rpy into --deploy")
    ap.add_argument("--out", default="", help="a picture of the marker and the table reprojected")
    a = ap.parse_args(argv)

    import cv2

    from placemate.drivers.kinect import CameraKinectConfig
    from placemate.drivers.kinect.camera import Intrinsics
    from placemate.runtime.config import ConfigError, TableConfig, load_deploy

    camera, table = CameraKinectConfig(), TableConfig()
    try:
        if a.write and not a.deploy:
            raise CalibrationError("write: --write needs --deploy FILE")
        if a.deploy:
            deploy = load_deploy(a.deploy)
            table = deploy.table
            for p in deploy.processes.values():
                if isinstance(p.driver_config, CameraKinectConfig):
                    camera = p.driver_config
        image: np.ndarray | None = (live_frame(a.image, a.dictionary, a.marker_id)
                                    if a.image.isdigit() or a.image.lower().endswith(VIDEO_SUFFIXES)
                                    else cv2.imread(a.image))
        if image is None:
            raise CalibrationError(f"image: cannot read {a.image} (missing, or not an image OpenCV decodes)")
        h, w = image.shape[:2]
        i = Intrinsics.for_image(camera, w, h)
        k = camera_matrix(i.fx, i.fy, i.cx, i.cy)
        cal = calibrate(image, k, a.marker_size, (a.marker_xy[0], a.marker_xy[1]), a.marker_yaw, a.dictionary,
                        a.marker_id)
        x, y, z = cal.xyz
        roll, pitch, yaw = cal.rpy
        print(f"marker {cal.marker_id} ({a.dictionary}): reprojection error {cal.reprojection_px:.2f} px (RMS)")
        print(f"sensor_xyz = [{x:.4f}, {y:.4f}, {z:.4f}]")
        print(f"sensor_rpy = [{roll:.5f}, {pitch:.5f}, {yaw:.5f}]  "
              f"# degrees {math.degrees(roll):.1f}, {math.degrees(pitch):.1f}, {math.degrees(yaw):.1f}")
        if a.out:
            cv2.imwrite(a.out, draw(image, cal, k, table.size, table.grid))
            print(f"wrote {a.out}")
        if a.write:
            write_extrinsic(Path(a.deploy), cal)
            print(f"wrote sensor_xyz and sensor_rpy into {a.deploy}")
    except (CalibrationError, ConfigError) as e:
        print(f"placemate calibrate: {e}", file=sys.stderr)
        return 2
    return 0
