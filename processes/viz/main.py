"""The viz process: the robot live in Foxglove (or Lichtblick), over the SDK's WebSocket server.

Subscribes to every message key, converts each message with
`runtime.foxglove_channels.FoxgloveView` (the same channels a recording gets) and logs
them to a Foxglove WebSocket server at ws://bind:port/. The frames, the table, the held
object and the face are sent again every `transforms_period_s`, so a viewer that connects
late sees the scene in place. A process rather than a display driver: it watches every
key, where a display shows the face process's composed screens. Needs the `foxglove` extra.
"""

from __future__ import annotations

import importlib.util
import ipaddress
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from placemate.runtime.messages import BY_KEY, Scene, SceneObject
from placemate.runtime.process import Context, ProcessSpec, Stop

KEPT_UNWATCHED = frozenset({"scene", "arm/state", "planner/belief", "trial/event"})
EXTRA_HINT = "the viz process needs the foxglove extra: pip install 'placemate[foxglove]'"


@dataclass(frozen=True)
class VizOptions:
    """A Foxglove WebSocket server at ws://bind:port/. `port = 0` picks a free port; the
    address in use is logged and written to `address_file` (default
    `<run dir>/<process>.url`). A `bind` other than loopback serves the robot's whole
    state, unauthenticated, to the network it names (logged as a warning)."""

    bind: str = "127.0.0.1"
    port: int = 8766
    address_file: str = ""
    transforms_period_s: float = 1.0

    def __post_init__(self) -> None:
        if not 0 <= self.port <= 65535:
            raise ValueError(f"port: must be 0..65535 (0 picks a free port); got {self.port}")
        if not self.bind:
            raise ValueError("bind: give an address to listen on, e.g. 127.0.0.1")
        if not 0.1 <= self.transforms_period_s <= 60.0:
            raise ValueError(f"transforms_period_s: must be 0.1..60 seconds; got {self.transforms_period_s}")
        if importlib.util.find_spec("foxglove") is None:  # caught by `placemate check`, before `up`
            raise ValueError(EXTRA_HINT)


def is_loopback(bind: str) -> bool:
    try:
        return ipaddress.ip_address(bind).is_loopback
    except ValueError:
        return bind == "localhost"


def deploy_scene(ctx: Context) -> Scene:
    table, scene = ctx.deploy.table, ctx.deploy.scene
    return Scene(size=table.size, grid=table.grid,
                 objects=tuple(SceneObject(o.name, o.xy) for o in scene.objects), held=scene.held)


class LiveChannels:
    """Every Foxglove channel on a server's context, advertised from the start."""

    def __init__(self, context: Any) -> None:
        import foxglove

        from placemate.runtime.foxglove_channels import JSON_KEYS, JSON_PREFIX, SCHEMAS

        self.context = context  # the channels close when their context is dropped
        self.channels: dict[str, Any] = {
            topic: foxglove.Channel(topic, schema=cls.get_schema(), message_encoding="protobuf", context=context)
            for topic, cls in SCHEMAS.items()}
        for key in JSON_KEYS:
            self.channels[JSON_PREFIX + key] = foxglove.Channel(JSON_PREFIX + key, context=context)

    def watched(self) -> bool:
        """Whether any viewer subscribes to any channel."""
        return any(channel.has_sinks() for channel in self.channels.values())

    def log(self, outs: list[Any]) -> None:
        now = time.time_ns()
        for out in outs:
            channel = self.channels[out.topic]
            channel.log(out.message if isinstance(out.message, dict) else out.message.encode(), log_time=now)


def start(ctx: Context) -> Stop | None:
    import foxglove

    from placemate.processes.viz.face import FaceJpegs
    from placemate.runtime.foxglove_channels import FoxgloveView, Frames, frames_of

    options: VizOptions = ctx.options
    node = ctx.node
    frames = frames_of(ctx.deploy.processes, Frames((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
    view = FoxgloveView(deploy_scene(ctx), frames, FaceJpegs())
    context = foxglove.Context()
    try:
        server = foxglove.start_server(name=f"placemate {ctx.deploy.robot.name}", host=options.bind,
                                       port=options.port, context=context)
    except Exception as e:  # the SDK raises its own error type for a port in use
        raise OSError(f"port: cannot listen on {options.bind}:{options.port} ({e}); "
                      "choose another port, or 0 for a free one") from None
    shown = f"[{options.bind}]" if ":" in options.bind else options.bind
    url = f"ws://{shown}:{server.port}/"
    address_file = Path(options.address_file) if options.address_file else ctx.run_dir / f"{ctx.name}.url"
    address_file.parent.mkdir(parents=True, exist_ok=True)
    address_file.write_text(url + "\n")
    if not is_loopback(options.bind):
        ctx.log.warning("bind = %r: the live view is served unauthenticated beyond this machine", options.bind)
    ctx.log.info("Foxglove live view at %s (address in %s)", url, address_file)
    live = LiveChannels(context)
    live.log(view.start(time.time()))
    prefix = ctx.deploy.ns + "/"

    def on_sample(key: str, data: bytes) -> None:
        topic = key[len(prefix):] if key.startswith(prefix) else key
        # Unwatched, only what a late viewer needs is converted: the scene, the arm (the
        # held object), beliefs and trial events (the face); skeletons and rays are not.
        if topic in BY_KEY and (topic in KEPT_UNWATCHED or live.watched()):
            live.log(view.convert(topic, data))

    node.subscribe_raw("**", on_sample)
    node.every(options.transforms_period_s, lambda: live.log(view.snapshot(time.time())))

    def stop() -> None:
        server.stop()
        address_file.unlink(missing_ok=True)

    return stop


SPEC = ProcessSpec(options=VizOptions, drivers={}, start=start)
