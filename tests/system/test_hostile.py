"""Hostile input: the whole robot under the supervisor keeps running trials, and succeeding,
while `tests/fuzz_bus.py` publishes garbage and absurd messages on every key for 60 s.

What each process does with what the fuzzer sends (all of it from `src = "fuzz"`):

- every subscriber rejects (and counts, in `stats/<name>` and so in `placemate status`)
  random bytes, broken headers, wrong types, huge arrays, NaN and out-of-range numbers;
- planner: ignores (counts under `ignored`) stops of trials it is not running; a
  pointing off the table, a relation to an object that is not in the scene and an arm
  state of a publisher that is not the arm must not change its trial (see
  docs/reliability.md for what the planner itself checks);
- arm: obeys `arm/command` only from `command_sources` (default: the planner); anyone
  else's command is rejected and counted without moving the arm or changing its state;
- tracking (sim person): answers `planner/action` only from the planner and only of its
  own trial; a stop of another trial or a repeated start of its trial changes nothing;
- face: shows beliefs, actions, scenes and trial events from the planner and arm states
  from the arm only; a repeated start of the shown trial changes nothing.

The fuzzer never sends a valid `trial/control start` for a new trial or an on-table
pointing: those are what any user may send, not hostile input.
"""

from __future__ import annotations

import math
import subprocess
import sys
import threading
import tomllib
from pathlib import Path
from typing import Any

import pytest

from placemate.app.trials import TrialOutcome, ade_of, make_jobs, run_trials
from placemate.drivers.kinect import SimKinectConfig
from placemate.drivers.sim.person import PersonParams
from placemate.processes.face.state import DisplayState
from placemate.processes.tracking.pointing import TrackingOptions
from placemate.runtime.config import TableConfig, load_deploy
from placemate.runtime.geometry import Extrinsic
from placemate.runtime.messages import (
    Action,
    ArmCommand,
    ArmState,
    Expression,
    Goal,
    Scenario,
    Scene,
    TrialControl,
    TrialEvent,
)
from placemate.runtime.supervisor import query_status
from tests.support.fuzz_bus import BLOCK, KIND_WEIGHTS, FuzzReport, fuzz
from tests.support.harness import REPO, System

# The speech process joins the system once it exists; until then the trials use gestures only.
HAS_SPEECH = (REPO / "processes" / "speech" / "main.py").exists()
CONFIG = "GY-HF" if HAS_SPEECH else "G-HF"
PROCESSES = ("planner", "tracking", "arm", "face", *(("speech",) if HAS_SPEECH else ()))
# A person who points at the goal in every step with a steady hand (the sensor noise stays):
# the trials must succeed, so the verdict is about the hostile input, not a rare hard trial.
# (With point_sigma > 0 the sim person lowers and raises the arm between steps, and the
# tracker's targets during the raise pull a step's median toward the person.)
PERSON = "p_point=1,point_sigma=0"
FUZZ_SECONDS = 60.0
FUZZ_RATE = 50.0  # messages per second over all keys
FUZZ_SEED = 10


def robot_deploy(**overrides: dict[str, Any]) -> dict[str, Any]:
    """deploy/sim.toml for a test: the harness's bus and namespace, the face on a free port,
    without the speech process until it exists; `overrides` update processes' tables."""
    d = tomllib.loads((REPO / "deploy" / "sim.toml").read_text())
    d.pop("bus")
    d.pop("robot")
    d["processes"]["face"]["port"] = 0
    if not HAS_SPEECH:
        d["processes"].pop("speech")
    for name, table in overrides.items():
        d["processes"][name].update(table)
    return d


def bring_up(system: System) -> None:
    system.up()
    system.open()
    for name in PROCESSES:
        system.wait_alive(name, timeout=90)


def trial_ok(o: TrialOutcome, ade: float) -> bool:
    return o.placed and o.error_m <= ade + 1e-9


def describe(o: TrialOutcome) -> str:
    goal = o.job.scenario.goals[-1].xy
    return (f"trial {o.job.trial}: {o.event} goal {goal} error {100 * o.error_m:.1f} cm, "
            f"{len(o.actions)} actions in {o.wall_s:.1f} s")


def status_rejected(system: System, tries: int = 10) -> dict[str, str]:
    """The rejected column of `placemate status` as a user runs it, by process. A fresh
    session's query often ends before it has learned every process's `stats/<name>` (the
    column shows "-"; a request with the lead), so the command is run again, as a user
    would, and each process's latest number is kept."""
    rejected: dict[str, str] = {}
    for _ in range(tries):
        out = subprocess.run([sys.executable, "-m", "placemate.app.cli", "status", "--deploy", str(system.path)],
                             capture_output=True, text=True, timeout=60, cwd=REPO)
        assert out.returncode == 0, out.stderr
        for line in out.stdout.splitlines()[1:]:
            cells = line.split()
            if cells and cells[-1] != "-":
                rejected[cells[0]] = cells[-1]
        if all(name in rejected for name in PROCESSES):
            break
    print("placemate status, rejected:", rejected)
    return rejected


@pytest.mark.timeout(240)
def test_trials_succeed_while_every_key_is_fuzzed(system: System) -> None:
    system.deploy.update(robot_deploy())
    bring_up(system)
    assert system.client is not None and system.node is not None
    deploy = load_deploy(str(system.path), [])
    ade = ade_of(deploy)
    events = system.inbox(TrialEvent)
    commands = system.inbox(ArmCommand)
    states = system.inbox(ArmState)

    reports: list[FuzzReport] = []
    stop = threading.Event()
    objects = {o.name for o in deploy.scene.objects}
    fuzzer = threading.Thread(target=lambda: reports.append(fuzz(
        system.publish_raw, deploy.table.size, objects, seconds=FUZZ_SECONDS, rate=FUZZ_RATE,
        seed=FUZZ_SEED, stop=stop)), name="fuzzer", daemon=True)
    jobs = make_jobs(deploy, [CONFIG], [("simple", 40)], seed=3, person=PERSON)
    outcomes: list[TrialOutcome] = []
    fuzzer.start()
    try:
        # Trials one after another for as long as the fuzzer runs (the last one ends after it).
        for o in run_trials(system.client, jobs, timeout_s=90):
            outcomes.append(o)
            print(describe(o), flush=True)
            if not fuzzer.is_alive():
                break
    finally:
        stop.set()
        fuzzer.join(timeout=10)
    report = reports[0]
    print("\n".join(report.lines()))

    status = query_status(system.node)
    assert status is not None, "the supervisor did not answer"
    rejected = status_rejected(system)
    for name in PROCESSES:
        assert status[name]["state"] == "running" and status[name]["restarts"] == 0, (name, status[name])
    # Every process subscribes to some fuzzed key, and all of them counted rejections, which
    # `placemate status` shows in its last column.
    for name in PROCESSES:
        assert status[name]["rejected_total"] > 0, (name, status[name])
        assert int(rejected.get(name, "0")) > 0, (name, rejected)
    print("planner ignored:", status["planner"].get("ignored"))

    assert report.seconds >= FUZZ_SECONDS - 1 and report.total >= 0.8 * FUZZ_SECONDS * FUZZ_RATE
    assert len(outcomes) >= 2, "fewer than two trials in 60 s"
    assert all(trial_ok(o, ade) for o in outcomes), [describe(o) for o in outcomes if not trial_ok(o, ade)]
    # Every end the test took was the planner's (the fuzzer's events are for other trials).
    ours = {o.job.trial for o in outcomes}
    ends = [(e, h) for e, h in events.items if e.trial in ours and e.kind != "started"]
    assert ends and all(h.src == "planner" for _, h in ends), [h.src for _, h in ends]
    # The arm answered only the planner: every command id it reports is one the planner sent.
    planner_ids = {c.id for c, h in commands.items if h.src == "planner"}
    arm_ids = {s.last_id for s, h in states.items if h.src == "arm" and s.last_id is not None}
    assert arm_ids <= planner_ids, sorted(arm_ids - planner_ids)[:5]


# --- the content checks the processes make, without a bus ---

def test_the_sim_person_keeps_its_trial_through_foreign_stops_and_repeated_starts() -> None:
    from placemate.drivers.kinect.sim import SimKinect
    from placemate.drivers.sim.person import SimulatedPerson
    from placemate.runtime.grid import Grid

    table = TableConfig()
    objects = {"bowl": (0.3, 0.45)}
    options = TrackingOptions()
    driver = SimKinect(SimKinectConfig(), Extrinsic.from_pose(options.sensor_xyz, options.sensor_rpy),
                       table, objects)
    person = PersonParams(p_point=1.0).to_mapping()
    scenario = Scenario(goals=(Goal((0.4, 0.6), 0),), seed=1, person=person)
    driver.on_trial(TrialControl("start", 4, "G", "simple", scenario))
    wanted = driver.wanted
    assert wanted == SimulatedPerson(scenario, objects, Grid(table.size, table.grid)).pointing(0)
    elsewhere = Scenario(goals=(Goal((0.9, 1.7), 0),), seed=2, person=person)
    driver.on_trial(TrialControl("stop", 1_000_000, "G", "simple"))  # another trial's stop
    driver.on_trial(TrialControl("start", 4, "G", "simple", elsewhere))  # a repeat of the running one
    driver.on_action(Action(1_000_000, 0, "place", (1, 1), (0.1, 0.1), None))  # another trial's place
    assert driver.wanted == wanted
    driver.on_trial(TrialControl("stop", 4, "G", "simple"))
    assert driver.wanted is None


def test_the_face_keeps_its_trial_through_a_repeated_start() -> None:
    scene = Scene(size=(1.135, 1.88), grid=(9, 15), objects=(), held="box")
    state = DisplayState(scene)
    assert state.on_control(TrialControl("start", 2, "GY-HF", "simple"))
    state.action = "hover [1, 2]"
    assert not state.on_control(TrialControl("start", 2, "GY-HF", "simple"))
    assert state.action == "hover [1, 2]"
    assert state.on_control(TrialControl("start", 3, "GY-HF", "simple"))
    assert state.action is None


def test_the_fuzzer_sends_every_kind_on_every_key_and_only_absurd_valid_ones() -> None:
    """One full round of the fuzzer into a list: every key gets payloads, all but the absurd
    kind are invalid, and no valid payload is a start, an on-table pointing or a trial of
    the test's numbers."""
    from placemate.runtime.messages import MESSAGE_TYPES, MessageError, Pointing, decode

    sent: list[tuple[str, bytes]] = []
    table = TableConfig()
    one_round = len(MESSAGE_TYPES) * BLOCK * sum(KIND_WEIGHTS.values())  # every (key, kind) once
    report = fuzz(lambda k, p: sent.append((k, p)), table.size, {"bowl"}, seconds=60.0, rate=4000.0,
                  max_messages=one_round, seed=1)
    assert {k for k, _ in sent} == {t.KEY for t in MESSAGE_TYPES}
    types = {t.KEY: t for t in MESSAGE_TYPES}
    valid = 0
    for key, payload in sent:
        try:
            header, msg = decode(types[key], payload)
        except MessageError:
            continue
        valid += 1
        assert header.src == "fuzz"
        if isinstance(msg, TrialControl):
            assert msg.cmd == "stop" and msg.trial >= 1_000_000
        if isinstance(msg, Pointing):
            x, y = msg.target
            assert not (0 <= x <= table.size[0] and 0 <= y <= table.size[1]), msg
        if isinstance(msg, Action | TrialEvent):
            assert msg.trial >= 1_000_000
        if isinstance(msg, Expression):
            assert msg.affirm is None and all(r.ref not in ("bowl", "robot") for r in msg.refs)
    assert valid == sum(n for (_, kind), n in report.sent.items() if kind == "absurd") > 0
    assert sum(report.invalid.values()) == len(sent) - valid
    assert not math.isnan(report.seconds)


def test_the_sim_speaker_keeps_its_trial_through_foreign_stops_and_repeated_starts() -> None:
    import logging

    from placemate.drivers.speech import SceneInfo, SimSpeechConfig
    from placemate.drivers.speech.sim import SimSpeech

    objects = {"bowl": (0.3, 0.45)}
    driver = SimSpeech(SimSpeechConfig(audio=False), SceneInfo(objects, TableConfig()), None,
                       logging.getLogger("test"))
    person = PersonParams(p_answer=1.0).to_mapping()
    driver.on_trial(TrialControl("start", 4, "GY", "simple",
                                 Scenario(goals=(Goal((0.4, 0.6), 0),), seed=1, person=person)))
    speaking = driver._follower.person
    assert speaking is not None
    driver.on_trial(TrialControl("stop", 1_000_000, "GY", "simple"))
    driver.on_trial(TrialControl("start", 4, "GY", "simple",
                                 Scenario(goals=(Goal((0.9, 1.7), 0),), seed=2, person=person)))
    assert driver._follower.person is speaking
    driver.on_trial(TrialControl("stop", 4, "GY", "simple"))
    assert driver._follower.person is None


@pytest.mark.timeout(90)
def test_the_arm_obeys_only_its_command_sources(system: System, tmp_path: Path) -> None:
    """By default only the planner commands the arm: a command from "test" is rejected and
    counted, and no state ever mentions it (the planner's next command is the barrier)."""
    import time

    import msgpack

    system.deploy["processes"]["arm"] = {"time_scale": 10.0, "cache_dir": str(tmp_path / "cache")}
    system.start("arm")
    system.open()
    states = system.inbox(ArmState)
    system.wait_alive("arm", timeout=60)
    states.get(timeout=10)
    system.publish(ArmCommand(1, "home", None))  # from "test", not a command source
    as_planner = {**ArmCommand(2, "home", None).to_wire(), "v": 1, "stamp": time.time(), "src": "planner",
                  "seq": 0}
    system.publish_raw(ArmCommand.KEY, msgpack.packb(as_planner))
    states.get(lambda s: s.last_id == 2, timeout=20)
    assert not [s for s in states.messages() if s.last_id == 1]
    rejected = system.stats("arm")["rejected"]
    assert rejected.get("arm/command from test") == 1, rejected
