"""A checkpoint the disk refuses: one clear error naming the path and the cause, the previous
checkpoint kept, and no temporary file left. The full disk is the kernel's own: the
temporary file is made a link to /dev/full, where every write fails with ENOSPC."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from placemate.processes.planner.checkpoint import Checkpoint, SaveError, load, save
from placemate.runtime.messages import TrialControl

SHAPE = (2, 2)


def checkpoint(step: int) -> Checkpoint:
    return Checkpoint(TrialControl("start", 3, "GYR-HF", "simple"), 1.0, step, np.full(4, 0.25), None, None,
                      False, None, 10)


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_a_full_disk_is_one_clear_error_and_leaves_the_old_checkpoint(tmp_path: Path) -> None:
    path = tmp_path / "planner-trial.json"
    save(path, checkpoint(1))
    os.symlink("/dev/full", tmp_path / "planner-trial.json.tmp")
    with pytest.raises(SaveError) as e:
        save(path, checkpoint(2))
    assert str(path) in str(e.value) and "No space left on device" in str(e.value)
    assert [p.name for p in tmp_path.iterdir()] == ["planner-trial.json"], "a temporary file was left"
    old = load(path, SHAPE)
    assert old is not None and old.step == 1


def test_a_folder_that_is_not_there_names_the_path(tmp_path: Path) -> None:
    (tmp_path / "a-file").write_text("")
    path = tmp_path / "a-file" / "planner-trial.json"
    with pytest.raises(SaveError, match=r"checkpoint .*a-file/planner-trial\.json: Not a directory"):
        save(path, checkpoint(1))
