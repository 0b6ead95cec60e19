"""`placemate up` runs `check`'s checks before it spawns anything: each bad deploy file of
tests/unit/runtime/test_check.py makes it exit 2 with the message, no traceback and no
process started."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from tests.unit.runtime.test_check import BAD, listening, placemate, write_bad

pytestmark = pytest.mark.timeout(120)
__all__ = ["listening"]  # the fixture, shared with the check tests


@pytest.mark.parametrize("case", sorted(BAD))
def test_up_exits_2_before_starting_anything(case: str, tmp_path: Path, listening: Callable[[], int]) -> None:
    run_dir = tmp_path / "run"
    res = placemate("up", str(write_bad(case, tmp_path, listening)), "--run-dir", str(run_dir),
                    "--state-dir", str(tmp_path / "state"))
    out = res.stdout + res.stderr
    _, key, words = BAD[case]
    assert res.returncode == 2, out
    assert f"{key}:" in out and words in out, out
    assert "Traceback" not in out, out
    assert "started " not in out, "a process was started"
    assert not run_dir.exists(), "the run folder was made"
