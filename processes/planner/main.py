"""The planner process: the belief, the POMDP solver, the arm's actions and the trial lifecycle.

Subscribes to `gesture/pointing`, `language/expression`, `arm/state`, `trial/control`;
publishes `planner/belief`, `planner/action`, `arm/command`, `trial/event` and `scene`
(also answered as a queryable). With `reachable_only` it first asks the arm's
`arm/clearance` queryable for the cells the arm reaches, until the arm answers.

A trial starts with `trial/control start`: the belief is reset to uniform and the arm is sent
`home` (it takes a fresh object there). A step's window closes `step_period` seconds after
the arm has become idle; what the person did since the previous decision makes the step's
observation. At the window's end the planner updates, plans, publishes the committed belief
and the action, and sends the arm a hover or place. A WAIT starts the next window at once.
The trial ends when the place is done (`trial/event placed`, with the placed xy and the
duration), on `trial/control stop` (aborted) or when the arm fails or does not answer. When
the belief holds the goal to be where the arm cannot reach, the robot says so and hovers at
the nearest cell it reaches (`planner/action` `say`, `unreachable`); a yes places there
(reason `nearest_reachable`). After `max_steps` steps without a place it places its best
guess if that holds half the belief, else says so, takes the object home and the trial ends
aborted (reason `max_steps`). A `trial/control` under the
planner's own name that is not its own re-announcement is rejected and counted.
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

This module only wires the logic to the bus: the arm-command protocol is `arm_link.ArmLink`,
the trial (steps, arm reports, checkpoint contents, resume, preview pacing) is
`session.TrialSession`; here are the subscriptions, timers, publishing and the checkpoint file.
"""

from __future__ import annotations

import logging
import math
import time
from collections import Counter, deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from placemate.processes.planner import checkpoint
from placemate.processes.planner.arm_link import ArmLink, reachable_cells
from placemate.processes.planner.model import PROFILES, ModelConfig, PlacementModel
from placemate.processes.planner.profile import FOLDER as PEOPLE_FOLDER
from placemate.processes.planner.profile import PersonProfile, ProfileStore
from placemate.processes.planner.profile import SaveError as ProfileSaveError
from placemate.processes.planner.reach import UNREACHABLE_MIN, Reach
from placemate.processes.planner.session import (
    PreviewPacer,
    Setup,
    TrialSession,
    action_message,
    belief_message,
    held_xy,
)
from placemate.processes.planner.solver import Decision, SolverConfig
from placemate.runtime.config import ConfigError
from placemate.runtime.grid import XY, Grid
from placemate.runtime.messages import (
    ArmClearance,
    ArmState,
    Expression,
    Header,
    MessageError,
    Pointing,
    Scene,
    SceneObject,
    TrialControl,
    TrialEvent,
    decode,
    encode,
    mask_bytes,
)
from placemate.runtime.process import Context, ProcessSpec, Stop

ARM_TICK = 0.05  # s between checks of the arm command in flight for its resend and timeout
CLEARANCE_QUERY_TIMEOUT = 1.0  # s: one query of the arm's clearance map
CLEARANCE_RETRY = 0.1  # s between queries while the arm does not answer
CLEARANCE_NOTE_EVERY = 10.0  # s between "still waiting" log lines
OWN_CONTROLS_KEPT = 16  # re-announcements remembered to tell their echo from a client's message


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
    # with reachable_only: from this belief mass on unreachable cells the robot says it cannot
    # reach there and offers the nearest reachable cell (a yes places there)
    unreachable_min: float = UNREACHABLE_MIN
    max_steps: int = 150  # a trial not placed after this many steps: say so, home, aborted
    # learn each person's pointing offset and spread and error rates (calibrated profile);
    # false: the fixed model, for a person who cannot answer (a replayed recording)
    adapt: bool = True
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
        if not (math.isfinite(self.unreachable_min) and 0.5 < self.unreachable_min <= 1.0):
            raise ValueError(f"unreachable_min: a probability in (0.5, 1], got {self.unreachable_min}")
        if not 1 <= self.max_steps <= 1_000_000:
            raise ValueError(f"max_steps: must be 1..1000000 steps, got {self.max_steps}")
        self.model_config()
        self.solver_config(0)

    def model_config(self) -> ModelConfig:
        return ModelConfig(profile=self.profile, k=self.k, sigma=self.sigma,
                           pointing_margin=self.pointing_margin)

    def solver_config(self, trial: int) -> SolverConfig:
        return SolverConfig(horizon=self.horizon, width=self.width, top_x=self.top_x,
                            seed=(self.seed + trial) % (1 << 62), place_min=self.place_min)


class Planner:
    """The bus adapter around `TrialSession` and `ArmLink`; every method runs on the node's loop."""

    def __init__(self, ctx: Context, valid: np.ndarray | None) -> None:
        self.ctx = ctx
        self.node = ctx.node
        self.log: logging.Logger = ctx.log
        self.options: PlannerOptions = ctx.options
        table = ctx.deploy.table
        self.grid = Grid((float(table.size[0]), float(table.size[1])),
                         (int(table.grid[0]), int(table.grid[1])))
        scene = ctx.deploy.scene
        objects: dict[str, XY] = {o.name: (float(o.xy[0]), float(o.xy[1])) for o in scene.objects}
        self.scene = Scene(size=self.grid.size, grid=self.grid.shape,
                           objects=tuple(SceneObject(n, xy) for n, xy in objects.items()),
                           held=scene.held, reachable=None if valid is None else mask_bytes(valid))
        model = PlacementModel(self.grid, objects, self.options.model_config())
        reach = None if valid is None else Reach(self.grid, valid, self.options.unreachable_min)
        self.setup = Setup(model, self.options.solver_config, valid, self.options.pointing_margin,
                           scene.held, clock=time.monotonic, wall=time.time,
                           max_steps=self.options.max_steps, reach=reach, adapt=self.options.adapt)
        self.link = ArmLink(time.monotonic, ArmLink.first_id(time.time()), timeout=self.options.arm_timeout)
        self.pacer = PreviewPacer(time.monotonic)
        self.active: TrialSession | None = None
        self.window_timer: Any = None  # the running trial's step window
        self.arm: ArmState | None = None
        self.ignored: Counter[str] = Counter()
        self.own_controls: deque[tuple[int, float]] = deque(maxlen=OWN_CONTROLS_KEPT)  # (seq, stamp)
        self.checkpoint_path = ctx.state_dir / checkpoint.FILE  # outlives the run: a new supervisor resumes
        self.checkpoint_fault = ""
        self.gone: dict[str, float] = {}  # deploy processes whose liveliness went: since (monotonic)
        self.seen: set[str] = set()  # deploy processes whose liveliness this planner has seen
        self.resumes = 0
        # The people's learned profiles, kept across runs like the checkpoint.
        self.profiles = ProfileStore(ctx.state_dir / PEOPLE_FOLDER)
        self.profile_failures = 0  # profiles that could not be saved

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
        n.every(ARM_TICK, self.arm_tick)

    def publish_scene(self) -> None:
        self.node.publish(self.scene)

    def stats(self) -> dict[str, Any]:
        """For the `stats/planner` queryable, which zenoh's thread answers: read only."""
        t = self.active
        return {"ignored": dict(list(self.ignored.items())),
                "trial": None if t is None else t.trial, "resumed": self.resumes,
                "faults": [self.checkpoint_fault] if self.checkpoint_fault else [],
                "profile_failures": self.profile_failures}

    def ignore(self, what: str) -> None:
        if self.ignored[what] == 0:
            self.log.info("ignoring %s (further ones are counted)", what)
        self.ignored[what] += 1

    # --- inputs ---

    def on_pointing(self, msg: Pointing, header: Header) -> None:
        t = self.active
        if t is None:
            self.ignore("pointing outside a trial")
        elif not t.add_pointing(msg.target):
            self.ignore("pointing off the table")
        else:
            self.preview_soon()

    def on_expression(self, msg: Expression, header: Header) -> None:
        t = self.active
        if t is None:
            self.ignore("expression outside a trial")
            return
        t.add_expression(msg.affirm, msg.refs)
        self.preview_soon()

    def on_control(self, msg: TrialControl, header: Header) -> None:
        if header.src == self.ctx.name:
            if (header.seq, header.stamp) not in self.own_controls:
                self.node.reject(TrialControl.KEY, header.src, f"src: {header.src!r} is the planner's own "
                                 "name (it re-announces trials under it); publish under another name")
            return  # else our own re-announcement of the running trial
        t = self.active
        if msg.cmd == "start":
            if t is not None and t.trial == msg.trial:
                self.ignore("start of the trial already running")
                return
            if t is not None:
                self.end_trial("aborted", None, "replaced")
            self.start_trial(msg)
            return
        if t is None or t.trial != msg.trial:
            self.ignore("stop for another trial" if t is not None else "stop outside a trial")
            return
        if self.link.pending is not None:
            self.node.publish(self.link.stop())
        self.end_trial("aborted", None, "stop")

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
        first = process not in self.seen
        self.seen.add(process)
        if since is None and not first:
            return
        if since is not None:
            self.log.info("%s back after %.1f s", process, time.monotonic() - since)
        if t is None:
            return
        # First sight mid-trial: this planner resumed a trial (a restarted supervisor's) that
        # the process, new too, has not heard of.
        if process == "arm":
            self.arm_back(t)
        else:
            self.announce(t)

    def announce(self, t: TrialSession) -> None:
        """Tell a process that joined mid-trial (a restarted tracker, speech or display) what
        runs: the trial's start, then the last action (the simulated person acts on both)."""
        h = self.node.publish(t.control)
        self.own_controls.append((h.seq, h.stamp))
        a = t.last_action()
        if a is not None:
            self.publish_action(t, t.step_index - 1, a)

    def arm_back(self, t: TrialSession) -> None:
        """The arm restarted: resend the command in flight, or check where it holds the object
        before the next decision."""
        if t.arm_restarted():
            p = self.link.pending
            assert p is not None
            self.log.info("resending arm command %d (%s) to the restarted arm", p.id, p.kind)
            self.node.publish(self.link.send())

    def on_arm_state(self, msg: ArmState, header: Header) -> None:
        self.arm = msg
        t = self.active
        if t is None:
            return
        if msg.fault is not None:
            # A latched fault refuses every motion until the operator recovers the arm.
            self.log.warning("arm fault: %s; aborting trial %d (placemate arm recover clears it)",
                             msg.fault, t.trial)
            self.end_trial("aborted", None, "arm_fault")
            return
        back = t.misplaced(msg)
        if back is not None:
            self.log.info("the arm is not holding the %s at [%.2f, %.2f] after its restart; hovering "
                          "there again", self.scene.held, back[0], back[1])
            self.cancel_window()  # the window's observations are kept
            t.command("hover", back)
            self.send_command(t)
            return
        done = self.link.on_state(msg)
        if done is None:
            return
        if not done.ok:
            self.log.warning("arm %s failed: %s", done.command.kind, done.error or "no reason given")
        end = t.arm_done(done, msg)
        if end is not None:
            self.end_trial(end.kind, end.xy, end.reason)
            return
        self.save(t)
        self.open_window()

    def arm_tick(self) -> None:
        """Resend the command in flight while no arm state mentions it; abort on its timeout."""
        again = self.link.resend_due()
        if again is not None:
            self.node.publish(again)
        lost = self.link.timed_out()
        if lost is not None:
            self.log.warning("arm command %d (%s) not done within %.0f s; aborting the trial",
                             lost.id, lost.kind, self.options.arm_timeout)
            self.end_trial("aborted", None, "arm_timeout")

    # --- the trial ---

    def start_trial(self, msg: TrialControl) -> None:
        held = None if self.arm is None else held_xy(self.arm, self.grid)
        t = TrialSession.begin(self.setup, msg, self.link, held, self.person_profile(msg.person))
        self.active = t
        self.node.publish(self.scene)
        self.node.publish(TrialEvent(trial=msg.trial, kind="started", step=0, xy=None,
                                     duration=0.0))
        self.log.info("trial %d started (%s, %s)", msg.trial, msg.config, msg.task)
        self.send_command(t)

    def end_trial(self, kind: str, xy: XY | None, reason: str) -> None:
        t = self.active
        if t is None:
            return
        self.cancel_window()
        self.link.forget()
        self.active = None
        duration = t.duration()
        self.node.publish(TrialEvent(trial=t.trial, kind=kind, step=t.step_index, xy=xy,
                                     duration=duration, reason=reason))
        # After the event: a kill in between resumes a trial whose end the arm's record repeats.
        self.clear_checkpoint()
        self.learn(t)
        self.log.info("trial %d %s (%s) after %d steps, %.1f s", t.trial, kind, reason, t.step_index,
                      duration)

    def send_command(self, t: TrialSession) -> None:
        """Put the trial's new outstanding arm command, checkpointed before it goes out."""
        self.save(t)
        self.node.publish(self.link.send())

    def open_window(self) -> None:
        if self.active is not None:
            self.window_timer = self.node.after(self.options.step_period, self.end_step)

    def cancel_window(self) -> None:
        if self.window_timer is not None:
            self.window_timer.cancel()
            self.window_timer = None

    def end_step(self) -> None:
        t = self.active
        if t is None:
            return
        self.window_timer = None
        step = t.step()
        self.save(t)  # the committed step, before anyone hears of it
        self.node.publish(belief_message(t.trial, step.index, self.grid, step.belief, True))
        self.publish_action(t, step.index, step.decision)
        if step.offer is not None:
            o = step.offer
            self.log.info("trial %d step %d: the belief holds the goal at [%d, %d], out of reach; %s at "
                          "the nearest reachable cell [%d, %d]", t.trial, step.index, o.goal[0], o.goal[1],
                          step.decision.kind, o.cell[0], o.cell[1])
        elif step.decision.kind == "home":
            self.log.info("trial %d: %d steps without a place (max_steps); taking the %s home", t.trial,
                          step.index + 1, self.scene.held)
        if step.moves:
            self.node.publish(self.link.send())
        else:
            self.open_window()

    def publish_action(self, t: TrialSession, step: int, d: Decision) -> None:
        self.node.publish(action_message(t.trial, step, self.grid, d, self.scene.held, t.offer))

    # --- the people's profiles ---

    def person_profile(self, person: str) -> PersonProfile:
        """The profile of the trial's person; the neutral prior for a new or unknown one, and
        for one whose file is unusable (reported; the next save replaces it)."""
        profile, problem = self.profiles.load(person)
        if problem is not None:
            self.log.warning("profile of person %r not used: %s; starting from the neutral prior",
                             person, problem)
        return profile

    def learn(self, t: TrialSession) -> None:
        """Keep what the trial taught about its person (none for the unknown person "")."""
        if not t.control.person:
            return
        profile = t.core.learned()
        try:
            self.profiles.save(profile)
        except ProfileSaveError as e:  # the next trial with this person starts from the old one
            if self.profile_failures == 0:
                self.log.error("%s; further failures are counted (stats: profile_failures)", e)
            self.profile_failures += 1
            return
        ox, oy = profile.offset()
        self.log.info("person %r after %d trials: pointing offset [%+.3f, %+.3f] m, spread %.2f m, "
                      "answer error %.2f, reference error %.2f", profile.person, profile.trials,
                      ox, oy, profile.spread(), profile.answer_error, profile.ref_error)

    # --- the checkpoint ---

    def save(self, t: TrialSession) -> None:
        try:
            checkpoint.save(self.checkpoint_path, t.checkpoint())
            self.checkpoint_fault = ""
        except checkpoint.SaveError as e:  # the trial goes on; only a restart would lose it
            if str(e) != self.checkpoint_fault:
                self.log.error("%s; the trial goes on, but a restart cannot resume it", e)
            self.checkpoint_fault = str(e)

    def clear_checkpoint(self) -> None:
        try:
            checkpoint.clear(self.checkpoint_path)
        except checkpoint.SaveError as e:  # a stale checkpoint is refused by its age on the next start
            self.log.error("%s", e)
            self.checkpoint_fault = str(e)

    def resume(self) -> None:
        """Go on with the trial of a checkpoint left by this planner before a restart."""
        path = self.checkpoint_path
        try:
            cp = checkpoint.load(path, self.grid.shape)
        except checkpoint.CheckpointError as e:
            self.log.warning("not resuming from %s: %s", path, e)
            self.clear_checkpoint()
            return
        if cp is None:
            return
        age = time.time() - cp.written
        if age > self.options.resume_within:
            self.log.info("not resuming trial %d: its checkpoint is %.0f s old (resume_within %.0f s)",
                          cp.control.trial, age, self.options.resume_within)
            self.clear_checkpoint()
            return
        t = TrialSession.resume(self.setup, cp, self.link, self.person_profile(cp.control.person))
        self.active = t
        self.resumes += 1
        p = self.link.pending
        self.log.info("resumed trial %d at step %d from its checkpoint (%.1f s old; %s)", t.trial,
                      t.step_index, age, "no arm command in flight" if p is None
                      else f"resending arm command {p.id} ({p.kind})")
        if p is None:
            self.open_window()
        else:
            self.node.publish(self.link.send())

    # --- previews ---

    def preview_soon(self) -> None:
        """Publish the preview right after the observations already queued on the loop (see
        `PreviewPacer`)."""
        wait = self.pacer.request()
        if wait is None:
            return
        if wait > 0:
            self.node.after(wait, self.preview_now)
        else:
            self.node.post(self.preview_now)

    def preview_now(self) -> None:
        self.pacer.fired()
        self.publish_preview()

    def publish_preview(self) -> None:
        """The open window's belief; on each new observation and every preview_period."""
        t = self.active
        if t is None:
            return
        self.pacer.published()
        self.node.publish(belief_message(t.trial, t.step_index, self.grid, t.preview(), False))


def wait_for_clearance(ctx: Context) -> np.ndarray | None:
    """The cells the arm reaches, asked of the arm's `arm/clearance` queryable until a valid
    answer comes (None if the planner is told to stop meanwhile)."""
    options: PlannerOptions = ctx.options
    deploy = ctx.deploy
    if options.arm_sources and not any(s in deploy.processes for s in options.arm_sources):
        raise ConfigError("processes.planner.reachable_only",
                          f"needs the arm's clearance map, but no arm process ({', '.join(options.arm_sources)}) "
                          "is in the deploy file; add [processes.arm] or set reachable_only = false")
    shape = (int(deploy.table.grid[0]), int(deploy.table.grid[1]))
    node, log = ctx.node, ctx.log
    log.info("waiting for the arm's clearance map (query %s/%s): with reachable_only the planner "
             "plans only where the arm reaches; reachable_only = false needs no arm", node.ns,
             ArmClearance.KEY)
    started = time.monotonic()
    note_at = started + CLEARANCE_NOTE_EVERY
    while not node.stopping:
        for _, data in node.query(ArmClearance.KEY, timeout=CLEARANCE_QUERY_TIMEOUT):
            try:
                header, reply = decode(ArmClearance, data)
            except MessageError as e:
                node.reject(ArmClearance.KEY, "queryable", str(e))
                continue
            try:
                valid = reachable_cells(header, reply, shape, options.arm_sources)
            except ValueError as e:
                node.reject(ArmClearance.KEY, header.src, str(e))
                continue
            log.info("reachable cells from %s: %d of %d (after %.1f s)", header.src, int(valid.sum()),
                     valid.size, time.monotonic() - started)
            return valid
        now = time.monotonic()
        if now >= note_at:
            log.info("still waiting for the arm's clearance map (%.0f s)", now - started)
            note_at = now + CLEARANCE_NOTE_EVERY
        time.sleep(CLEARANCE_RETRY)  # a retry period, not a synchronisation
    return None


def start(ctx: Context) -> Stop | None:
    valid = None
    if ctx.options.reachable_only:
        valid = wait_for_clearance(ctx)
        if valid is None:
            return None  # stopped while waiting
    planner = Planner(ctx, valid)
    planner.wire()
    planner.resume()
    return None


SPEC = ProcessSpec(options=PlannerOptions, drivers={}, start=start)
