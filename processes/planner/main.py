"""The planner process: the belief, the POMDP solver, the arm's actions and the trial lifecycle.

Subscribes to `gesture/pointing`, `language/expression`, `arm/state`, `trial/control`;
publishes `planner/belief`, `planner/action`, `arm/command`, `trial/event` and `scene`
(also answered as a queryable).

A trial starts with `trial/control start`: the belief is reset to uniform and the arm is sent
`home` (it takes a fresh object there). A step's window closes `step_period` seconds after
the arm has become idle; what the person did since the previous decision makes the step's
observation. At the window's end the planner updates, plans, publishes the committed belief
and the action, and sends the arm a hover or place. A WAIT starts the next window at once.
The trial ends when the place is done (`trial/event placed`, with the placed xy and the
duration), on `trial/control stop` (aborted) or when the arm fails or does not answer.
While a trial runs the belief is published right after each new observation (coalesced:
one preview per burst) and at least 10 times a second (a preview of the open window,
`committed` false). Messages outside a trial, or for another trial, are ignored and counted
(in the `stats/planner` reply under `ignored`).

Crash recovery: the trial is checkpointed (`<run dir>/planner-trial.json`, replaced
atomically) at its start, at every committed step and whenever an arm command is sent or
done; a restarted planner resumes from it and resends the command in flight with its id.
When another process of the deploy file comes back during a trial, the planner re-announces
the trial (its `trial/control` start, then the last action) for it; when the arm comes back,
the planner resends the command in flight, or puts the object back where the trial assumes
it (a restarted simulation is at neutral).
"""

from __future__ import annotations

import logging
import math
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from placemate.processes.planner import checkpoint
from placemate.processes.planner.model import (
    PROFILES,
    XY,
    Grid,
    ModelConfig,
    PlacementModel,
    confusion,
    entropy,
)
from placemate.processes.planner.solver import Decision, SolverConfig
from placemate.processes.planner.trial import TrialCore
from placemate.processes.planner.window import StepWindow
from placemate.runtime.messages import (
    Action,
    ArmCommand,
    ArmState,
    Belief,
    Expression,
    Header,
    Pointing,
    Scene,
    SceneObject,
    TrialControl,
    TrialEvent,
    encode,
)
from placemate.runtime.process import Context, ProcessSpec, Stop

RESEND_PERIOD = 1.0  # s without any arm state mentioning a command before it is sent again
PREVIEW_MIN_GAP = 0.002  # s: at most one observation-driven preview per this interval
ARM_AT_TOLERANCE = 0.05  # m: the arm holds the object where the trial assumes it


@dataclass(frozen=True)
class PlannerOptions:
    profile: str = "calibrated"  # likelihood profile: calibrated | paper
    horizon: int = 2  # planning horizon H
    width: int = 8  # sampled observations per action C
    top_x: float = 0.0  # HOVER/PLACE candidates: 0 = argmax only, else the top fraction
    place_min: float | None = None  # PLACE only from this belief on; unset: the profile's
    seed: int = 0  # the solver's seed (plus the trial number)
    step_period: float = 1.0  # s: the observation window after the arm is idle
    preview_period: float = 0.08  # s between beliefs published during a trial (>= 10 Hz)
    arm_timeout: float = 30.0  # s: an arm command not done by then aborts the trial
    k: float = 0.995  # probability the goal stays put per step
    sigma: float = 0.12  # pointing spread, m
    # m: a pointing this far off the table is the tracker's spread around an aim at an edge
    # cell and counts (tracking's edge_margin); one farther off is ignored and counted
    pointing_margin: float = 0.15
    reachable_only: bool = True  # HOVER/PLACE only where the arm's clearance map allows
    resume_within: float = 120.0  # s: a trial checkpoint older than this is not resumed
    # who may feed the belief and report the arm (empty: anyone); others are rejected, counted
    pointing_sources: tuple[str, ...] = ("tracking",)
    speech_sources: tuple[str, ...] = ("speech",)
    arm_sources: tuple[str, ...] = ("arm",)

    def __post_init__(self) -> None:
        if self.profile not in PROFILES:
            raise ValueError(f"profile: must be one of {', '.join(PROFILES)}; got {self.profile!r}")
        for name in ("step_period", "preview_period", "arm_timeout", "resume_within"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be positive seconds, got {v}")
        if not (math.isfinite(self.pointing_margin) and 0.0 <= self.pointing_margin <= 1.0):
            raise ValueError(f"pointing_margin: must be within 0..1 metres, got {self.pointing_margin}")
        if self.preview_period > 0.1:
            raise ValueError(f"preview_period: must be <= 0.1 s (10 Hz), got {self.preview_period}")
        self.model_config()
        self.solver_config(0)

    def model_config(self) -> ModelConfig:
        return ModelConfig(profile=self.profile, k=self.k, sigma=self.sigma)

    def solver_config(self, trial: int) -> SolverConfig:
        return SolverConfig(horizon=self.horizon, width=self.width, top_x=self.top_x,
                            seed=(self.seed + trial) % (1 << 62), place_min=self.place_min)


@dataclass
class ActiveTrial:
    control: TrialControl  # the trial's start (for the checkpoint and for late joiners)
    core: TrialCore
    started: float  # monotonic
    started_wall: float  # UNIX time, kept across planner restarts
    window: StepWindow
    pending: int | None = None  # the arm command id in flight
    pending_kind: str = ""
    pending_xy: XY | None = None
    acked: bool = False  # an arm state has mentioned the pending command
    window_timer: Any = None
    arm_timer: Any = None
    resend_timer: Any = None
    dirty: bool = True  # the preview needs recomputing
    check_arm: bool = False  # the arm is back from a restart: check it holds the object where assumed

    @property
    def trial(self) -> int:
        return self.control.trial

    @property
    def config(self) -> str:
        return self.control.config


def belief_message(trial: int, step: int, grid: Grid, b: np.ndarray, committed: bool) -> Belief:
    i = int(np.argmax(b))
    return Belief(
        trial=trial,
        step=step,
        shape=grid.shape,
        probs=b.astype("<f4").tobytes(),
        argmax=grid.cell(i),
        p_max=float(min(1.0, b[i])),
        entropy=entropy(b),
        confusion=confusion(b),
        committed=committed,
    )


class Planner:
    """The bus adapter around `TrialCore`; every method runs on the node's loop."""

    def __init__(self, ctx: Context) -> None:
        self.ctx = ctx
        self.node = ctx.node
        self.log: logging.Logger = ctx.log
        self.options: PlannerOptions = ctx.options
        table = ctx.deploy.table
        self.grid = Grid((float(table.size[0]), float(table.size[1])),
                         (int(table.grid[0]), int(table.grid[1])))
        scene = ctx.deploy.scene
        self.objects: dict[str, XY] = {o.name: (float(o.xy[0]), float(o.xy[1]))
                                       for o in scene.objects}
        self.model = PlacementModel(self.grid, self.objects, self.options.model_config())
        self.scene = Scene(size=self.grid.size, grid=self.grid.shape,
                           objects=tuple(SceneObject(n, xy) for n, xy in self.objects.items()),
                           held=scene.held)
        self.valid = self.reachable_cells() if self.options.reachable_only else None
        self.active: ActiveTrial | None = None
        self.arm: ArmState | None = None
        self.next_id = time.time_ns() // 1_000_000  # unique across planner restarts
        self.ignored: Counter[str] = Counter()
        self.preview: np.ndarray | None = None
        self.preview_due = False  # a preview for new observations is posted or scheduled
        self.preview_at = 0.0  # monotonic time of the last preview published
        self.last_target: XY | None = None  # the xy of the last hover/place sent
        self.checkpoint_path = ctx.run_dir / checkpoint.FILE
        self.gone: dict[str, float] = {}  # deploy processes whose liveliness went: since (monotonic)
        self.resumes = 0

    def reachable_cells(self) -> np.ndarray:
        """The arm's clearance map, for the arm this deploy file configures (its base and
        hover height), from the cache the arm process shares."""
        from placemate.drivers.arm.clearance import clearance_map
        from placemate.drivers.arm.kinematics import ArmGeometry

        arm = self.ctx.deploy.processes.get("arm")
        arm_options = arm.options if arm is not None else None
        geometry = ArmGeometry()
        cache = self.ctx.run_dir.parent / "cache"
        if arm_options is not None:
            geometry = ArmGeometry(base=arm_options.base, hover_height=arm_options.hover_height)
            if arm_options.cache_dir:
                cache = Path(arm_options.cache_dir)
        valid: np.ndarray = clearance_map(self.ctx.deploy.table, self.ctx.deploy.scene, cache,
                                          geometry=geometry)
        self.log.info("reachable cells: %d of %d", int(valid.sum()), valid.size)
        return valid

    # --- wiring ---

    def wire(self) -> None:
        n = self.node
        o = self.options
        n.subscribe(Pointing, self.on_pointing, sources=o.pointing_sources)
        n.subscribe(Expression, self.on_expression, sources=o.speech_sources)
        n.subscribe(ArmState, self.on_arm_state, sources=o.arm_sources)
        n.subscribe(TrialControl, self.on_control)
        n.watch_alive(self.on_alive)
        scene_bytes = encode(self.scene, Header(stamp=time.time(), src=self.ctx.name, seq=0))
        n.queryable(Scene.KEY, lambda: scene_bytes)
        n.serve_stats(self.stats)
        n.after(0.0, self.publish_scene)
        n.every(self.options.preview_period, self.publish_preview)

    def publish_scene(self) -> None:
        self.node.publish(self.scene)

    def stats(self) -> dict[str, Any]:
        """For the `stats/planner` queryable, which zenoh's thread answers: read only."""
        t = self.active
        return {"ignored": dict(list(self.ignored.items())),
                "trial": None if t is None else t.trial, "resumed": self.resumes}

    def ignore(self, what: str) -> None:
        if self.ignored[what] == 0:
            self.log.info("ignoring %s (further ones are counted)", what)
        self.ignored[what] += 1

    # --- inputs ---

    def on_pointing(self, msg: Pointing, header: Header) -> None:
        t = self.active
        if t is None:
            self.ignore("pointing outside a trial")
            return
        x, y = msg.target
        m = self.options.pointing_margin
        if not (-m <= x <= self.grid.size[0] + m and -m <= y <= self.grid.size[1] + m):
            self.ignore("pointing off the table")
            return
        t.window.add_pointing(msg.target)
        t.dirty = True
        self.preview_soon()

    def on_expression(self, msg: Expression, header: Header) -> None:
        t = self.active
        if t is None:
            self.ignore("expression outside a trial")
            return
        t.window.add_expression(msg.affirm, msg.refs)
        t.dirty = True
        self.preview_soon()

    def on_control(self, msg: TrialControl, header: Header) -> None:
        if header.src == self.ctx.name:
            return  # our own re-announcement of the running trial
        t = self.active
        if msg.cmd == "start":
            if t is not None and t.trial == msg.trial:
                self.ignore("start of the trial already running")
                return
            if t is not None:
                self.end_trial("aborted", None)
            self.start_trial(msg)
            return
        if t is None or t.trial != msg.trial:
            self.ignore("stop for another trial" if t is not None else "stop outside a trial")
            return
        if t.pending is not None:
            self.command("stop", None)
        self.end_trial("aborted", None)

    def on_alive(self, process: str, alive: bool) -> None:
        """A process of the deploy file went or came back (a restart): keep the trial going."""
        if process == self.ctx.name or process not in self.ctx.deploy.processes:
            return
        t = self.active
        if not alive:
            self.gone[process] = time.monotonic()
            if t is not None:
                extra = f" (arm_timeout {self.options.arm_timeout:.0f} s)" if process == "arm" else ""
                self.log.warning("%s gone; keeping trial %d%s", process, t.trial, extra)
            return
        since = self.gone.pop(process, None)
        if since is None:
            return
        self.log.info("%s back after %.1f s", process, time.monotonic() - since)
        if t is None:
            return
        if process == "arm":
            self.arm_back(t)
        else:
            self.announce(t)

    def announce(self, t: ActiveTrial) -> None:
        """Tell a process that joined mid-trial (a restarted tracker, speech or display) what
        runs: the trial's start, then the last action (the simulated person acts on both)."""
        self.node.publish(t.control)
        a = t.core.last_action
        if a is not None:
            self.publish_action(t, t.core.step_index - 1, a)

    def arm_back(self, t: ActiveTrial) -> None:
        """The arm restarted: resend the command in flight (same id: the arm runs it unless it
        had completed it), or check where it holds the object before the next decision."""
        if t.pending is not None:
            self.log.info("resending arm command %d (%s) to the restarted arm", t.pending, t.pending_kind)
            t.acked = False
            self.send_pending(t)
        else:
            t.check_arm = True

    def on_arm_state(self, msg: ArmState, header: Header) -> None:
        self.arm = msg
        t = self.active
        if t is not None and t.check_arm and t.pending is None and not msg.busy:
            t.check_arm = False
            self.restore_arm(t, msg)
            return
        if t is None or t.pending is None or msg.last_id != t.pending:
            return
        t.acked = True
        if msg.busy:
            return
        kind = t.pending_kind
        t.pending = None
        for timer in (t.arm_timer, t.resend_timer):
            if timer is not None:
                timer.cancel()
        if not msg.last_ok:
            self.log.warning("arm %s failed: %s", kind, msg.error or "no reason given")
            if kind != "hover":
                self.end_trial("aborted", None)
                return
        if kind == "place":
            self.end_trial("placed", msg.placed or msg.target or self.last_target)
            return
        held = self.held_xy(msg)
        if kind == "hover" and held is not None and msg.target is not None:
            held = msg.target  # where the arm really hovers, after its safer actions
        t.core.arm_at(held)
        self.save(t)
        self.open_window()

    def restore_arm(self, t: ActiveTrial, msg: ArmState) -> None:
        """After an arm restart: if the trial assumes the object held over the table (after a
        hover) and the arm is not there (a restarted simulation is at neutral), hover there
        again before the step's window closes; the window's observations are kept."""
        want = t.core.held_xy
        if want is None:
            return
        at = self.held_xy(msg)
        if at is not None and math.dist(at, want) <= ARM_AT_TOLERANCE:
            return
        self.log.info("the arm is not holding the %s at [%.2f, %.2f] after its restart; hovering "
                      "there again", self.scene.held, want[0], want[1])
        if t.window_timer is not None:
            t.window_timer.cancel()
            t.window_timer = None
        self.command("hover", want)

    def held_xy(self, msg: ArmState) -> XY | None:
        """The held object's table xy, if the arm holds it over the table."""
        x, y = msg.ee[0], msg.ee[1]
        if not msg.holding or not (0 <= x <= self.grid.size[0] and 0 <= y <= self.grid.size[1]):
            return None
        return (x, y)

    # --- the trial ---

    def start_trial(self, msg: TrialControl) -> None:
        held = None if self.arm is None else self.held_xy(self.arm)
        core = TrialCore(self.model, self.options.solver_config(msg.trial), msg.config,
                         self.valid, held)
        self.active = ActiveTrial(msg, core, time.monotonic(), time.time(), StepWindow())
        self.preview = core.belief
        self.node.publish(self.scene)
        self.node.publish(TrialEvent(trial=msg.trial, kind="started", step=0, xy=None,
                                     duration=0.0))
        self.log.info("trial %d started (%s, %s)", msg.trial, msg.config, msg.task)
        self.command("home", None)

    def end_trial(self, kind: str, xy: XY | None) -> None:
        t = self.active
        if t is None:
            return
        for timer in (t.window_timer, t.arm_timer, t.resend_timer):
            if timer is not None:
                timer.cancel()
        self.active = None
        duration = time.monotonic() - t.started
        self.node.publish(TrialEvent(trial=t.trial, kind=kind, step=t.core.step_index, xy=xy,
                                     duration=duration))
        # After the event: a kill in between resumes a trial whose end the arm's record repeats.
        checkpoint.clear(self.checkpoint_path)
        self.log.info("trial %d %s after %d steps, %.1f s", t.trial, kind, t.core.step_index,
                      duration)

    def command(self, kind: str, xy: XY | None) -> None:
        """Send the arm a command: a stop at once; anything else becomes the trial's pending
        command, checkpointed before it goes out."""
        t = self.active
        if t is None or kind == "stop":
            self.node.publish(ArmCommand(id=self.new_id(), kind=kind, xy=xy))
            return
        self.set_pending(t, kind, xy)
        self.save(t)
        self.send_pending(t)

    def new_id(self) -> int:
        cid = self.next_id
        self.next_id += 1
        return cid

    def set_pending(self, t: ActiveTrial, kind: str, xy: XY | None) -> None:
        t.pending, t.pending_kind, t.pending_xy, t.acked = self.new_id(), kind, xy, False
        t.check_arm = False  # the new command puts the arm where the trial wants it
        self.last_target = xy

    def send_pending(self, t: ActiveTrial) -> None:
        """Put the pending command (again: same id) and (re)arm its timeout and resends."""
        cid = t.pending
        assert cid is not None
        for timer in (t.arm_timer, t.resend_timer):
            if timer is not None:
                timer.cancel()
        self.node.publish(ArmCommand(id=cid, kind=t.pending_kind, xy=t.pending_xy))
        t.arm_timer = self.node.after(self.options.arm_timeout, lambda: self.arm_timed_out(cid))
        t.resend_timer = self.node.after(RESEND_PERIOD, lambda: self.resend(cid))

    def resend(self, cid: int) -> None:
        """Send a command again (same id) while no arm state has mentioned it: a message
        put before zenoh has routed it to the arm is lost. A duplicate that reaches the arm
        while it runs the command, or after it completed it, changes nothing."""
        t = self.active
        if t is None or t.pending != cid or t.acked:
            return
        self.node.publish(ArmCommand(id=cid, kind=t.pending_kind, xy=t.pending_xy))
        t.resend_timer = self.node.after(RESEND_PERIOD, lambda: self.resend(cid))

    def arm_timed_out(self, cid: int) -> None:
        t = self.active
        if t is not None and t.pending == cid:
            self.log.warning("arm command %d (%s) not done within %.0f s; aborting the trial",
                             cid, t.pending_kind, self.options.arm_timeout)
            self.end_trial("aborted", None)

    def open_window(self) -> None:
        t = self.active
        if t is not None:
            t.window_timer = self.node.after(self.options.step_period, self.end_step)

    def end_step(self) -> None:
        t = self.active
        if t is None:
            return
        t.window_timer = None
        obs = t.window.observation()
        t.window.clear()
        decision = t.core.step(obs)
        step = t.core.step_index - 1
        self.preview = t.core.belief
        t.dirty = False
        moves = decision.kind != "wait" and decision.cell is not None
        if moves and decision.cell is not None:
            self.set_pending(t, decision.kind, self.grid.center(decision.cell))
        self.save(t)  # the committed step, before anyone hears of it
        self.node.publish(belief_message(t.trial, step, self.grid, t.core.belief, True))
        self.publish_action(t, step, decision)
        if moves:
            self.send_pending(t)
        else:
            self.open_window()

    # --- the checkpoint ---

    def save(self, t: ActiveTrial) -> None:
        c = t.core
        pending = None if t.pending is None else checkpoint.Pending(t.pending, t.pending_kind, t.pending_xy)
        checkpoint.save(self.checkpoint_path, checkpoint.Checkpoint(
            control=t.control, started=t.started_wall, step=c.step_index, belief=c.belief,
            last_action=c.last_action, held_xy=c.held_xy, done=c.done, pending=pending,
            next_id=self.next_id))

    def resume(self) -> None:
        """Go on with the trial of a checkpoint left by this planner before a restart."""
        path = self.checkpoint_path
        try:
            cp = checkpoint.load(path, self.grid.shape)
        except checkpoint.CheckpointError as e:
            self.log.warning("not resuming from %s: %s", path, e)
            checkpoint.clear(path)
            return
        if cp is None:
            return
        age = time.time() - cp.written
        if age > self.options.resume_within:
            self.log.info("not resuming trial %d: its checkpoint is %.0f s old (resume_within %.0f s)",
                          cp.control.trial, age, self.options.resume_within)
            checkpoint.clear(path)
            return
        core = TrialCore(self.model, self.options.solver_config(cp.control.trial), cp.control.config,
                         self.valid, cp.held_xy)
        core.belief, core.step_index, core.last_action, core.done = (cp.belief, cp.step,
                                                                      cp.last_action, cp.done)
        elapsed = max(0.0, time.time() - cp.started)
        t = ActiveTrial(cp.control, core, time.monotonic() - elapsed, cp.started, StepWindow())
        self.active = t
        self.preview = core.belief
        self.next_id = max(self.next_id, cp.next_id)
        self.resumes += 1
        p = cp.pending
        self.log.info("resumed trial %d at step %d from its checkpoint (%.1f s old; %s)", t.trial,
                      core.step_index, age, "no arm command in flight" if p is None
                      else f"resending arm command {p.id} ({p.kind})")
        if p is None:
            self.open_window()
            return
        t.pending, t.pending_kind, t.pending_xy = p.id, p.kind, p.xy
        self.last_target = p.xy
        self.send_pending(t)

    def publish_action(self, t: ActiveTrial, step: int, d: Decision) -> None:
        xy = None if d.cell is None else self.grid.center(d.cell)
        held = self.scene.held
        question = {"hover": f"Should I put the {held} here?",
                    "wait": f"Where should I put the {held}?"}.get(d.kind)
        self.node.publish(Action(trial=t.trial, step=step, kind=d.kind, cell=d.cell, xy=xy,
                                 question=question))

    def preview_soon(self) -> None:
        """Publish the preview right after the observations already queued on the loop: a
        burst costs one preview, and at most one per PREVIEW_MIN_GAP however fast they come."""
        if self.preview_due:
            return
        self.preview_due = True
        wait = self.preview_at + PREVIEW_MIN_GAP - time.monotonic()
        if wait > 0:
            self.node.after(wait, self.preview_now)
        else:
            self.node.post(self.preview_now)

    def preview_now(self) -> None:
        self.preview_due = False
        self.publish_preview()

    def publish_preview(self) -> None:
        """The open window's belief; on each new observation and every preview_period."""
        t = self.active
        if t is None:
            return
        self.preview_at = time.monotonic()
        if t.dirty or self.preview is None:
            self.preview = t.core.preview(t.window.observation()) if not t.window.empty \
                else t.core.belief
            t.dirty = False
        self.node.publish(belief_message(t.trial, t.core.step_index, self.grid, self.preview,
                                         False))


def start(ctx: Context) -> Stop | None:
    planner = Planner(ctx)
    planner.wire()
    planner.resume()
    return None


SPEC = ProcessSpec(options=PlannerOptions, drivers={}, start=start)
