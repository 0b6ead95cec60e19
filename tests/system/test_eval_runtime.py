"""`placemate eval --runtime`: the evaluator's trials through the multi-process system give
what the in-process evaluator gives."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from placemate.app.eval_cli import cli
from placemate.app.evaluation import EvalSettings, Evaluator, reachable_cells
from placemate.runtime.config import SceneConfig, TableConfig
from tests.support.harness import System


@pytest.mark.timeout(120)
def test_runtime_runs_the_same_trials_on_the_bus(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    deploy = {"processes": {"planner": {}, "tracking": {"driver": "sim"},
                            "speech": {"driver": "sim"}, "arm": {"driver": "file"}}}
    path = System(tmp_path, deploy).write()  # a free port and a namespace of its own
    out = tmp_path / "runtime.json"
    code = cli(["--runtime", "--deploy", str(path), "--configs", "GYR", "--tasks", "simple",
                "--trials", "2", "--time-scale", "10", "--trial-timeout", "60",
                "--json", str(out), "--quiet"])
    assert code == 0, capsys.readouterr().err
    doc = json.loads(out.read_text())
    assert doc["mode"] == "runtime" and doc["time_scale"] == 10.0
    (row,) = doc["results"]
    assert row["config"] == "GYR" and row["trials"] == 2 and row["unplaced"] == 0
    valid, _ = reachable_cells(TableConfig(), SceneConfig(), None)
    in_process = Evaluator(EvalSettings(configs=("GYR",), tasks=("simple",), trials=2),
                           valid=valid)
    expected = [in_process.run_trial("GYR", "simple", i) for i in range(2)]
    assert row["success"]["mean"] == sum(r.success for r in expected) / 2
    assert abs(row["steps"]["mean"] - sum(r.steps for r in expected) / 2) <= 3
