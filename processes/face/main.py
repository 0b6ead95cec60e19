"""The face process: the heat map of the belief and the robot's face, on a display.

Subscribes to `planner/belief`, `planner/action`, `scene`, `arm/state`, `trial/control`
and `trial/event`; draws a screen (see `processes.face.compose`) and hands it to the
display driver. A live display (web) gets the latest screen whenever anything shown
changed, drawn once per burst of messages; a recording (file) gets one screen per
belief and one per trial event (so the pleased face after a placement is recorded).
At start the scene is asked of the planner's queryable, so a restarted face process
draws the right table at once; until an answer it uses the deploy file's. With `camera`,
the tracking camera's view (`camera/image`) is drawn in a corner: a live display redraws
for each image, a recording shows the latest one in its screens.
"""

from __future__ import annotations

import functools
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from placemate.drivers.face import FileDisplayConfig, WebDisplayConfig
from placemate.runtime.messages import (
    Action,
    ArmState,
    Belief,
    CameraImage,
    Header,
    MessageError,
    Scene,
    SceneObject,
    TrialControl,
    TrialEvent,
    decode,
)
from placemate.runtime.process import Context, ProcessSpec, Stop

FRAME_PERIOD_S = 1.0 / 30.0
MODES = ("none", "H", "HF")
SCENE_QUERY_TIMEOUT_S = 2.0
CAMERA_STALE_S = 2.0  # the camera view goes when no image came for this long
CAMERA_SILENT_S = 30.0  # a camera view with no image this long after start is worth a warning


@dataclass(frozen=True)
class FaceOptions:
    """`initial`: what to show before the first trial names its configuration ("HF" heat
    map and face, "H" heat map, "none"); `transition_s`: how long a change of emotion
    takes; `warm`: draw the whole face library at start; `planner_sources` and
    `arm_sources`: whose beliefs, actions, scenes and trial events (the planner's) and arm
    states (the arm's) are shown (others are rejected and counted; empty: anyone's).
    `trial/control` is taken from anyone: whoever starts a trial is a user. `camera`: show
    the tracking camera's view (`camera/image` from `camera_sources`, with the skeleton
    and the pointing ray drawn) in the screen's bottom-right corner, for the operator; the
    person at the table sees it too, so it is off for the study's trials."""

    initial: str = "HF"
    transition_s: float = 0.3
    warm: bool = True
    planner_sources: tuple[str, ...] = ("planner",)
    arm_sources: tuple[str, ...] = ("arm",)
    camera: bool = False
    camera_sources: tuple[str, ...] = ("tracking",)

    def __post_init__(self) -> None:
        if self.initial not in MODES:
            raise ValueError(f"initial: must be one of {', '.join(MODES)}; got {self.initial!r}")
        if not 0.0 <= self.transition_s <= 5.0:
            raise ValueError(f"transition_s: must be 0..5 seconds; got {self.transition_s}")
        for name in ("planner_sources", "arm_sources", "camera_sources"):
            if not all(isinstance(s, str) and 0 < len(s) <= 64 for s in getattr(self, name)):
                raise ValueError(f"{name}: process names (1..64 characters), e.g. [\"planner\"]")


def deploy_scene(ctx: Context) -> Scene:
    table, scene = ctx.deploy.table, ctx.deploy.scene
    return Scene(size=table.size, grid=table.grid,
                 objects=tuple(SceneObject(o.name, o.xy) for o in scene.objects), held=scene.held)


def start(ctx: Context) -> Stop | None:
    import cv2
    import numpy as np

    from placemate.drivers.face import make_display
    from placemate.processes.face.belief import BeliefError
    from placemate.processes.face.compose import Composer
    from placemate.processes.face.state import DisplayState

    options: FaceOptions = ctx.options
    node = ctx.node
    composer = Composer(transition_s=options.transition_s)
    if options.warm:
        composer.warm()
    display = make_display(ctx.driver, run_dir=ctx.run_dir, name=ctx.name, log=ctx.log)
    state = DisplayState(deploy_scene(ctx), mode=options.initial)
    pending = False
    animation: object | None = None
    camera: np.ndarray | None = None  # the latest camera view, decoded
    camera_at = 0.0
    camera_images = 0

    def draw() -> None:
        nonlocal pending, animation
        pending = False
        frame, animating = composer.render(state, time.monotonic(), camera)
        status = state.status()
        display.show(frame, {**status, "camera_images": camera_images} if options.camera else status)
        if animating and not display.every_frame and animation is None:
            animation = node.after(FRAME_PERIOD_S, animate)

    def animate() -> None:
        nonlocal animation
        animation = None
        draw()

    def changed() -> None:
        """Draw once the messages already queued are applied (one screen per burst)."""
        nonlocal pending
        if display.every_frame or pending:
            return
        pending = True
        node.post(draw)

    def on_belief(msg: Belief, header: Header) -> None:
        try:
            state.on_belief(msg)
        except BeliefError as e:
            node.reject(Belief.KEY, header.src, str(e))
            return
        if display.every_frame:
            draw()
        else:
            changed()

    def on(update: Callable[[Any], bool], record: bool = False) -> Callable[[Any, Header], None]:
        """A handler applying `update`; a recording also gets a screen for it if `record`."""
        def handler(msg: Any, header: Header) -> None:
            if update(msg):
                if record and display.every_frame:
                    draw()
                else:
                    changed()
        return handler

    planner, arm = options.planner_sources, options.arm_sources
    node.subscribe(Belief, on_belief, sources=planner)
    node.subscribe(Scene, on(state.on_scene), sources=planner)
    node.subscribe(ArmState, on(state.on_arm_state), sources=arm)
    node.subscribe(Action, on(state.on_action), sources=planner)
    node.subscribe(TrialControl, on(state.on_control))
    node.subscribe(TrialEvent, on(state.on_event, record=True), sources=planner)

    def ask_scene() -> None:
        for _, data in node.query(Scene.KEY, timeout=SCENE_QUERY_TIMEOUT_S):
            try:
                _, scene = decode(Scene, data)
            except MessageError as e:
                node.post(functools.partial(node.reject, Scene.KEY, "queryable", str(e)))
                continue
            node.post(functools.partial(apply_scene, scene))
            return

    def apply_scene(scene: Scene) -> None:
        if state.on_scene(scene):
            changed()

    def on_camera(msg: CameraImage, header: Header) -> None:
        nonlocal camera, camera_at, camera_images
        image = cv2.imdecode(np.frombuffer(msg.jpeg, np.uint8), cv2.IMREAD_COLOR)
        if image is None or image.shape[:2] != (msg.height, msg.width):
            node.reject(CameraImage.KEY, header.src,
                        f"jpeg: not a JPEG of the message's {msg.width}x{msg.height} pixels")
            return
        camera, camera_at = image, time.monotonic()
        camera_images += 1
        changed()

    def drop_stale_camera() -> None:
        nonlocal camera
        if camera is not None and time.monotonic() - camera_at > CAMERA_STALE_S:
            camera = None
            changed()

    def warn_if_no_camera() -> None:
        if camera_images == 0:
            ctx.log.warning("camera = true but no camera/image came in %.0f s: is the tracking process on "
                            "the camera driver with image_rate > 0?", CAMERA_SILENT_S)

    if options.camera:
        node.subscribe(CameraImage, on_camera, sources=options.camera_sources)
        node.every(CAMERA_STALE_S / 2, drop_stale_camera)
        node.after(CAMERA_SILENT_S, warn_if_no_camera)
        ctx.log.info("camera view on: showing camera/image from %s", ", ".join(options.camera_sources) or "anyone")

    threading.Thread(target=ask_scene, name="face-scene-query", daemon=True).start()
    if not display.every_frame:
        changed()
    return display.close


SPEC = ProcessSpec(
    options=FaceOptions,
    drivers={"web": WebDisplayConfig, "file": FileDisplayConfig},
    start=start,
)
