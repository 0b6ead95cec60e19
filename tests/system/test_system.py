"""The whole robot on two cores: every process of deploy/sim.toml under the supervisor,
trials with the simulated person, driver swaps, a long run, and record/replay."""

from __future__ import annotations

import io
import json
import math
import os
import signal
import subprocess
import sys
import urllib.request
from pathlib import Path
from typing import Any

import pytest

from placemate.app.trials import TrialJob, TrialOutcome, ade_of, make_jobs, run_trials
from placemate.processes.speech.parser import parse
from placemate.runtime.config import load_deploy
from placemate.runtime.messages import Action, Belief, Goal, Scenario, TrialEvent, Utterance, decode
from placemate.runtime.recording import Recorder, read, replay_messages
from placemate.runtime.supervisor import query_status
from tests.support.harness import REPO, System, robot_deploy

pytestmark = pytest.mark.timeout(240)

FAST: dict[str, dict[str, Any]] = {}  # deploy/sim.toml as shipped


def bring_up(system: System, *sets: str) -> Any:
    system.up(*sets)
    system.open()
    deploy = load_deploy(system.path, sets)
    for name in deploy.processes:
        system.wait_alive(name, timeout=90)
    return deploy


def jobs(deploy: Any, task_counts: list[tuple[str, int]], seed: int = 3) -> list[TrialJob]:
    return make_jobs(deploy, ["GYR-HF"], task_counts, seed)


def run(system: System, job_list: list[TrialJob]) -> list[TrialOutcome]:
    assert system.client is not None
    return list(run_trials(system.client, job_list, timeout_s=90))


def succeeded(o: TrialOutcome, ade: float) -> bool:
    return o.placed and o.error_m <= ade + 1e-9


def test_a_trial_through_every_process(system: System) -> None:
    system.deploy.update(robot_deploy(**FAST))
    deploy = bring_up(system)
    events = system.inbox(TrialEvent)
    beliefs = system.inbox(Belief)
    (o,) = run(system, jobs(deploy, [("simple", 1)]))
    assert succeeded(o, ade_of(deploy)), o
    mine = [(e, h) for e, h in events.items if e.trial == o.job.trial]
    assert [e.kind for e, _ in mine] == ["started", "placed"]
    started_at, placed_at = mine[0][1].stamp, mine[1][1].stamp
    assert o.actions and o.actions[-1].kind == "place"
    assert all(a.kind in ("wait", "hover") for a in o.actions[:-1])
    assert any(b.committed for b in beliefs.messages()) and any(not b.committed for b in beliefs.messages())
    assert placed_at > started_at
    # the face's page is served and shows the trial
    url = (system.run_dir / "face.url").read_text().strip()
    with urllib.request.urlopen(url, timeout=10) as page:
        assert page.status == 200 and b"<html" in page.read().lower()


def test_the_arm_driver_swaps_by_one_set(system: System) -> None:
    system.deploy.update(robot_deploy(**FAST))
    deploy = bring_up(system, "processes.arm.driver=file")
    assert deploy.processes["arm"].driver == "file"
    (o,) = run(system, jobs(deploy, [("simple", 1)]))
    assert succeeded(o, ade_of(deploy)), o
    log = system.run_dir / "arm-commands.jsonl"
    kinds = [json.loads(line)["kind"] for line in log.read_text().splitlines()]
    assert kinds[0] == "home" and kinds[-1] == "place"


def test_trial_and_record_commands_against_a_running_system(system: System, tmp_path: Path) -> None:
    """`placemate record` and `placemate trial --json` as a user runs them, in other shells."""
    system.deploy.update(robot_deploy(**FAST))
    bring_up(system)
    mcap, lines, out = tmp_path / "run.mcap", tmp_path / "run.jsonl", tmp_path / "trial.json"
    cli = [sys.executable, "-m", "placemate.app.cli"]
    recorder = subprocess.Popen([*cli, "record", str(mcap), "--deploy", str(system.path), "--duration", "25",
                                 "--export-json", str(lines)], cwd=REPO, start_new_session=True,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        trial = subprocess.run([*cli, "trial", "--deploy", str(system.path), "--config", "GYR-HF",
                                "--task", "simple", "--trials", "1", "--seed", "4", "--json", str(out)],
                               cwd=REPO, capture_output=True, text=True, timeout=120)
        assert trial.returncode == 0, trial.stdout + trial.stderr
        assert "success" in trial.stdout
        result = json.loads(out.read_text())
        (row,) = result["results"]
        assert row["config"] == "GYR-HF" and row["trials"] == 1 and row["success"]["mean"] == 1.0
        recorder.wait(timeout=60)
    finally:
        if recorder.poll() is None:
            os.killpg(recorder.pid, signal.SIGKILL)
    channels = {topic for topic, _, _ in read(mcap)}
    assert {"planner/action", "planner/belief", "arm/state", "trial/event", "kinect/skeleton"} <= channels
    from mcap.reader import make_reader

    with open(mcap, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    # the msgpack channels, and the Foxglove channels beside them (docs/foxglove.md)
    assert {c.message_encoding for c in summary.channels.values()} == {"msgpack", "protobuf", "json"}
    events = [json.loads(line) for line in lines.read_text().splitlines()]
    placed = [e for e in events if e["topic"] == "trial/event" and e["message"]["kind"] == "placed"]
    assert len(placed) == 1 and placed[0]["message"]["src"] == "planner"


def record_trial(system: System, job: TrialJob, path: Path) -> tuple[TrialOutcome, Path]:
    """Run one trial while recording every message under the namespace, then stop the
    system and write the recording to `path`."""
    assert system.client is not None
    out = io.BytesIO()
    recorder = Recorder(out, system.ns)
    system.client.node.subscribe_raw("**", recorder.add)
    (outcome,) = run(system, [job])
    assert outcome.placed, outcome
    system.close()
    recorder.finish()
    path.write_bytes(out.getvalue())
    return outcome, path


def test_tracking_and_speech_replay_recordings(system: System, tmp_path: Path) -> None:
    """Record what a sim person said and did in a trial, then run the same trial with the
    tracking `file` and speech `text` drivers replaying it (both chosen by --set)."""
    system.deploy.update(robot_deploy(**FAST))
    deploy = bring_up(system)
    # A person who points steadily and talks about the scene's objects each step: replayed,
    # they cannot answer the new run's questions, so what they show must carry the trial.
    person = "p_refer=1.0,p_attentive=0.0,p_point=1.0,point_sigma=0.04"
    job = make_jobs(deploy, ["GYR-HF"], [("simple", 1)], 5, person=person)[0]
    first, mcap = record_trial(system, job, tmp_path / "person.mcap")
    # the person's words as a transcript, timed from the first skeleton frame
    messages = list(read(mcap))
    t0 = next(t for topic, t, _ in messages if topic == "kinect/skeleton")
    # Only what stays true out of context: references to the scene's objects. Answers and
    # corrections ("yes", "a little to the left") referred to the first run's hovers.
    objects = [o.name for o in deploy.scene.objects]
    lines = []
    for topic, t, data in messages:
        if topic == "speech/utterance":
            _, u = decode(Utterance, data)
            e = parse(u.text, objects)
            if e.affirm is None and e.refs and all(r.ref != "robot" for r in e.refs):
                lines.append(f"{(t - t0) / 1e9:.3f} {u.text}")
    assert lines, "the person referred to no object in the recorded trial"
    transcript = tmp_path / "person.txt"
    transcript.write_text("\n".join(lines) + "\n")
    again = System(tmp_path / "again")
    (tmp_path / "again").mkdir()
    try:
        again.deploy.update(robot_deploy(**FAST))
        sets = ("processes.tracking.driver=file", f"processes.tracking.path={json.dumps(str(mcap))}",
                "processes.tracking.loop=true",
                "processes.speech.driver=text", f"processes.speech.path={json.dumps(str(transcript))}",
                "processes.speech.loop=true")
        deploy2 = bring_up(again, *sets)
        assert deploy2.processes["tracking"].driver == "file"
        assert deploy2.processes["speech"].driver == "text"
        from placemate.runtime.messages import Expression, Pointing

        pointings = again.inbox(Pointing)
        expressions = again.inbox(Expression)
        beliefs = again.inbox(Belief)
        (second,) = run(again, [TrialJob(job.trial, job.config, job.task, job.scenario)])
        last = beliefs.messages()[-1] if len(beliefs) else None
        assert second.placed, (f"{len(pointings)} pointings, {len(expressions)} expressions "
                               f"{[e.text for e in expressions.messages()][:5]}, last belief p_max "
                               f"{last.p_max if last else None} at {last.argmax if last else None}; "
                               f"goal cell {again.node and deploy.table}; {second.actions[-3:]}")
        print(f"recorded trial: {len(first.actions)} actions, error {100 * first.error_m:.1f} cm; "
              f"replayed inputs: {len(second.actions)} actions, error {100 * second.error_m:.1f} cm")
        assert second.error_m <= ade_of(deploy2) + 1e-9
    finally:
        again.close()


def test_a_recorded_trial_replays_to_the_same_actions(system: System, tmp_path: Path) -> None:
    """Record a trial of the whole robot; replay what the person did (the trial's start,
    the pointing and the words) into a fresh planner with the same seed and a fresh
    simulated arm: the planner decides the same sequence of actions."""
    system.deploy.update(robot_deploy(**FAST))
    deploy = bring_up(system)
    job = jobs(deploy, [("simple", 1)], seed=7)[0]
    o, mcap = record_trial(system, job, tmp_path / "trial.mcap")
    inputs = {"trial/control", "gesture/pointing", "language/expression"}
    messages = [m for m in read(mcap) if m[0] in inputs]
    recorded = [(a.step, a.kind, a.cell) for a in o.actions]
    fresh = System(tmp_path / "fresh")
    (tmp_path / "fresh").mkdir()
    try:
        fresh.deploy.update(robot_deploy(**FAST))
        processes = fresh.deploy["processes"]
        fresh.deploy["processes"] = {"planner": processes["planner"], "arm": processes["arm"]}
        fresh.up()
        fresh.open()
        fresh.wait_alive("planner", timeout=60)
        fresh.wait_alive("arm", timeout=60)
        actions = fresh.inbox(Action)
        assert fresh.client is not None
        replay_messages(fresh.client, messages, speed=1.0)
        actions.get(lambda a: a.kind == "place", timeout=30)
        replayed = [(a.step, a.kind, a.cell) for a in actions.messages()]
        print(f"recorded {len(recorded)} actions; replayed {len(replayed)}")
        assert replayed == recorded
    finally:
        fresh.close()


def test_the_replay_deploy_file_finds_the_recorded_goal(system: System) -> None:
    """deploy/replay.toml as shipped: the bundled recording of a person aiming at cell
    [2, 9] replayed through the tracker and the speech process, the arm's file driver."""
    system.deploy.update(robot_deploy("replay.toml"))
    deploy = bring_up(system)
    assert {p.driver for p in deploy.processes.values()} == {None, "file", "text", "web"}
    goal = (0.315, 1.191)
    job = TrialJob(1, "GYR-HF", "simple", Scenario(goals=(Goal(goal, 0),), seed=0))
    (o,) = run(system, [job])
    assert o.placed and o.event is not None and o.event.xy is not None, o
    print(f"replayed person: placed after {o.event.step} steps, {100 * o.error_m:.1f} cm from the aim")
    assert o.error_m <= ade_of(deploy) + 1e-9


@pytest.mark.timeout(600)
def test_twenty_trials_without_restarts_or_memory_growth(system: System) -> None:
    system.deploy.update(robot_deploy(**FAST))
    deploy = bring_up(system)
    assert system.node is not None
    ade = ade_of(deploy)
    job_list = jobs(deploy, [("simple", 10), ("complex", 10)], seed=11)
    rss: dict[int, dict[str, int]] = {}
    outcomes = []
    assert system.client is not None
    for i, o in enumerate(run_trials(system.client, job_list, timeout_s=90), start=1):
        outcomes.append(o)
        if i in (5, 20):
            status = query_status(system.node)
            assert status is not None
            rss[i] = {name: _rss_kb(s["pid"]) for name, s in status.items()}
            assert all(s["restarts"] == 0 for s in status.values()), status
    ok = sum(succeeded(o, ade) for o in outcomes)
    growth = {n: rss[20][n] / rss[5][n] - 1 for n in rss[5]}
    print(f"{ok}/20 trials succeeded; memory growth trial 5 -> 20: "
          + ", ".join(f"{n} {100 * g:+.1f}% ({rss[5][n] // 1024} -> {rss[20][n] // 1024} MB)"
                      for n, g in growth.items()))
    assert ok >= 19
    assert all(g <= 0.10 for g in growth.values()), growth


def _rss_kb(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise AssertionError(f"no VmRSS for {pid}")


def test_placed_xy_is_the_measured_rest_position(system: System) -> None:
    system.deploy.update(robot_deploy(**FAST))
    deploy = bring_up(system)
    (o,) = run(system, jobs(deploy, [("simple", 1)], seed=2))
    assert o.event is not None and o.event.xy is not None
    # the planner reports where the box came to rest, not the commanded cell centre
    place = o.actions[-1]
    assert place.xy is not None
    assert math.dist(place.xy, o.event.xy) < 0.02
    assert o.event.xy != place.xy

