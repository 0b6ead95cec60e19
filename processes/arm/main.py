"""The arm process: `arm/command` in, `arm/state` out (20 Hz and on every change), and its
clearance map (the cells the holding arm reaches) answered on the `arm/clearance` queryable.

Commands are decoded here rather than by the node so that a malformed one (a NaN, a
missing xy) is answered on `arm/state` with the reason, as well as counted as rejected.

Every completed command is appended to `<run dir>/arm-completed.jsonl` (fsynced before the
state reporting it goes out). After a restart the arm reads it back: its first state reports
the last completed command, and a commander's resend of a completed id is answered from
the record instead of being executed twice. A command that was running when the arm died
never completed, so its resend runs it (the driver starts from its real state: a restarted
pybullet simulation is at neutral holding a fresh box).

The arm watches its commander's liveliness. When the commander's token goes (a crash, a cut
link), the running motion is paused where it is and new motions are refused; when it comes
back (its token, or a command from it) the motion resumes, so the commander sees the same
command finish. After `hold_timeout` seconds gone the motion is stopped for good.

A fault on the arm (a reflex, a lost connection) latches in the driver and shows as
`fault` in `arm/state`; the driver recovers only when the operator asks, on `arm/recover`
(`placemate arm recover`): the request is carried out between motions and answered by
`recover_id` in the state, with `fault` cleared or still saying why.
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

from placemate.drivers.arm import FileArmConfig, FrankaArmConfig, PybulletArmConfig
from placemate.processes.arm.logic import MAX_COMPLETED, ArmCore, Completed
from placemate.runtime.config import DEPLOY_PATH
from placemate.runtime.messages import (
    MAX_PAYLOAD,
    ArmClearance,
    ArmCommand,
    ArmRecover,
    Header,
    MessageError,
    decode,
    encode,
    mask_bytes,
)
from placemate.runtime.process import Context, ProcessSpec, Stop

if TYPE_CHECKING:
    from placemate.drivers.arm.interface import Arm, MotionResult

STATE_PERIOD_S = 0.05
COMPLETED_FILE = "arm-completed.jsonl"


@dataclass(frozen=True)
class ArmOptions:
    """hover_height: the held box's bottom above the table while hovering (m);
    safer_actions: move targets to the nearest cell of the clearance map;
    base: the robot's base frame origin in the table frame (m);
    cache_dir: where the clearance map is cached ("" = <run dir>/../cache);
    command_sources: the processes whose `arm/command` the arm obeys (empty: anyone's).
    A command from any other publisher is rejected and counted without touching the
    arm or its reported state; `placemate pub` publishes as "pub";
    commander: the process whose liveliness the arm watches ("" = nobody): while it is gone
    the running motion is paused and new motions are refused;
    hold_timeout: seconds the commander may be gone before the paused motion is stopped."""

    hover_height: float = 0.15
    safer_actions: bool = True
    base: tuple[float, float, float] = (-0.25, 0.94, -0.10)
    cache_dir: str = field(default="", metadata=DEPLOY_PATH)
    command_sources: tuple[str, ...] = ("planner",)
    commander: str = "planner"
    hold_timeout: float = 20.0

    def __post_init__(self) -> None:
        if not all(isinstance(s, str) and 0 < len(s) <= 64 for s in self.command_sources):
            raise ValueError("command_sources: process names (1..64 characters), e.g. [\"planner\"]")
        if not isinstance(self.commander, str) or len(self.commander) > 64:
            raise ValueError("commander: a process name (up to 64 characters), e.g. \"planner\", or \"\" for nobody")
        if not (isinstance(self.hold_timeout, int | float) and math.isfinite(self.hold_timeout)
                and self.hold_timeout > 0):
            raise ValueError("hold_timeout: seconds (> 0) the commander may be gone, e.g. 20.0; "
                             f"got {self.hold_timeout!r}")
        from placemate.drivers.arm.kinematics import ArmGeometry

        ArmGeometry(base=self.base, hover_height=self.hover_height)  # raises naming the field


def start(ctx: Context) -> Stop | None:
    from placemate.drivers.arm import load_clearance, make_arm
    from placemate.drivers.arm.kinematics import ArmGeometry

    opts: ArmOptions = ctx.options
    geometry = ArmGeometry(base=opts.base, hover_height=opts.hover_height)
    table, scene = ctx.deploy.table, ctx.deploy.scene
    cache = Path(opts.cache_dir) if opts.cache_dir else ctx.state_dir / "cache"
    clearance = load_clearance(ctx.driver, table, scene, geometry, cache)
    ctx.log.info("clearance map: %d of %d cells valid (%.0f%%)", int(clearance.valid.sum()),
                 clearance.valid.size, 100 * clearance.fraction)
    # The planner asks for it at start-up (it plans only where this arm reaches).
    gx, gy = clearance.valid.shape
    clearance_reply = encode(ArmClearance(shape=(gx, gy), valid=mask_bytes(clearance.valid)),
                             Header(stamp=time.time(), src=ctx.name, seq=0))
    ctx.node.queryable(ArmClearance.KEY, lambda: clearance_reply)
    arm: Arm = make_arm(ctx.driver, table=table, scene=scene, geometry=geometry,
                        run_dir=ctx.run_dir, clearance=clearance)
    record_path = ctx.state_dir / COMPLETED_FILE  # outlives the run: no command runs twice
    completed = load_completed(record_path, ctx.log)
    if completed:
        ctx.log.info("restarted: %d completed commands on record, the last %d (%s)", len(completed),
                     completed[-1].id, completed[-1].kind)
    core = ArmCore(table.size, clearance.valid if opts.safer_actions else None, completed)
    node = ctx.node
    hold = CommanderHold()

    def publish_state() -> None:
        ee, _ = arm.endpoint_pose()
        node.publish(core.state(arm.joint_angles(), ee, arm.holding(), arm.fault()))

    def finished(result: MotionResult) -> None:
        if hold.stop_reason is not None and not result.ok:
            result = replace(result, error=hold.stop_reason)
        hold.stop_reason = None
        record = core.done(result)
        if record is not None:
            append_completed(record_path, record)
        if not result.ok:
            ctx.log.info("%s ended: %s", result.kind, result.error)
        publish_state()

    def on_done(result: MotionResult) -> None:
        node.post(lambda: finished(result))

    def on_command(cmd: ArmCommand) -> None:
        decision = core.command(cmd, arm.holding())
        if decision.action == "stop":
            arm.stop()
        elif decision.action == "start":
            if decision.kind == "hover" and decision.xy is not None:
                arm.hover(decision.xy, on_done)
            elif decision.kind == "place" and decision.xy is not None:
                arm.place(decision.xy, on_done)
            else:
                arm.move_to_neutral(on_done)
        elif decision.kind:
            ctx.log.info("command %s (%s) was completed before; reporting its result again", cmd.id,
                         decision.kind)
        elif not core.last_ok:
            ctx.log.info("command %s rejected: %s", cmd.id, core.error)
        publish_state()

    def on_raw(_key: str, data: bytes) -> None:
        src = _source(data)
        if opts.command_sources and src not in opts.command_sources:
            node.reject(ArmCommand.KEY, src, f"src: only {', '.join(opts.command_sources)} may command the arm")
            return
        if src == opts.commander:
            # Its command may overtake its liveliness token: either means it is back.
            commander_back()
        try:
            _, cmd = decode(ArmCommand, data)
        except MessageError as e:
            node.reject(ArmCommand.KEY, src, str(e))
            core.reject(_command_id(data), f"bad command: {e}")
            publish_state()
            return
        on_command(cmd)

    def on_recover(msg: ArmRecover, _header: Header) -> None:
        verdict = core.recover(msg.id)
        if verdict == "start":
            ctx.log.info("recovery %d asked; fault: %s", msg.id, arm.fault() or "none")
            arm.recover(lambda outcome: node.post(lambda: recovered(outcome)))
        elif verdict == "answered":
            ctx.log.info("recovery %d: nothing to recover while a motion is running", msg.id)
            publish_state()

    def recovered(outcome: str) -> None:
        core.recovered()
        if arm.fault() is None:
            ctx.log.info("recovery %s: %s", core.recover_id, outcome)
        else:
            ctx.log.error("recovery %s: %s; the arm stays faulted", core.recover_id, outcome)
        publish_state()

    def commander_gone() -> None:
        hold.gone()
        ctx.log.warning("commander %s gone; holding", opts.commander)
        core.refusing = f"commander gone: {opts.commander} is not alive"
        if core.busy:
            arm.pause()
        episode = hold.holds
        node.after(opts.hold_timeout, lambda: hold_expired(episode))
        publish_state()

    def commander_back() -> None:
        away = hold.back()
        if away is None:
            return
        ctx.log.info("%s back after %.1f s; resuming", opts.commander, away)
        core.refusing = None
        arm.resume()

    def hold_expired(episode: int) -> None:
        if hold.gone_since is None or hold.holds != episode:
            return  # the commander came back (and perhaps went again) in the meantime
        if core.busy:
            hold.stop_reason = f"stopped: {opts.commander} gone for more than {opts.hold_timeout:g} s"
            ctx.log.warning("%s", hold.stop_reason)
            arm.stop()

    def on_alive(process: str, alive: bool) -> None:
        if not opts.commander or process != opts.commander:
            return
        if alive:
            commander_back()
        elif hold.gone_since is None:
            commander_gone()
        hold.alive = alive  # after the pause: stats that say "gone" imply the arm holds

    node.subscribe_raw(ArmCommand.KEY, on_raw)
    # From any src: operator tools publish under their own names; in secure mode the
    # router admits the operator's certificate only (runtime.owners).
    node.subscribe(ArmRecover, on_recover)
    if opts.commander:
        node.watch_alive(on_alive)
    # `faults` is what `placemate status` prints under the process: the latched fault.
    node.serve_stats(lambda: {"commander_alive": hold.alive, "holds": hold.holds,
                              "faults": [fault] if (fault := arm.fault()) else []})
    node.every(STATE_PERIOD_S, publish_state)
    publish_state()
    return arm.close


class CommanderHold:
    """The commander's liveliness as the arm sees it and the hold while it is gone.
    Only the loop thread changes it; the stats queryable reads `alive` and `holds`."""

    def __init__(self) -> None:
        self.alive = False
        self.holds = 0  # times the commander went while the arm watched it
        self.gone_since: float | None = None
        self.stop_reason: str | None = None  # the error for the motion the hold timeout stops

    def gone(self) -> None:
        self.gone_since = time.monotonic()
        self.holds += 1

    def back(self) -> float | None:
        """Seconds the commander was gone, or None if it was not."""
        if self.gone_since is None:
            return None
        away = time.monotonic() - self.gone_since
        self.gone_since = None
        return away


def load_completed(path: Path, log: logging.Logger) -> list[Completed]:
    """The completed commands on record, oldest first; a torn or foreign line is skipped."""
    try:
        lines = path.read_text().splitlines()[-MAX_COMPLETED:]
    except FileNotFoundError:
        return []
    records = []
    for n, line in enumerate(lines, 1):
        try:
            records.append(Completed.from_json(json.loads(line)))
        except ValueError as e:  # json.JSONDecodeError is a ValueError
            log.warning("%s: skipping line %d of the last %d: %s", path, n, len(lines), e)
    return records


def append_completed(path: Path, record: Completed) -> None:
    """Append one record and fsync it: it is on disk before any state reports it done."""
    with open(path, "a") as f:
        f.write(json.dumps(record.to_json()) + "\n")
        f.flush()
        os.fsync(f.fileno())


def _unpacked(data: bytes) -> dict[str, object]:
    import msgpack

    if len(data) > MAX_PAYLOAD:  # never unpacked: the node rejects these on their length first
        return {}
    try:
        m = msgpack.unpackb(data, raw=False)
    except Exception:
        return {}
    return m if isinstance(m, dict) else {}


def _command_id(data: bytes) -> int | None:
    cid = _unpacked(data).get("id")
    return cid if isinstance(cid, int) and not isinstance(cid, bool) and cid >= 0 else None


def _source(data: bytes) -> str:
    src = _unpacked(data).get("src")
    return src if isinstance(src, str) and len(src) <= 64 else "?"


SPEC = ProcessSpec(options=ArmOptions,
                   drivers={"pybullet": PybulletArmConfig, "file": FileArmConfig, "franka": FrankaArmConfig},
                   start=start)
