"""Shared fixtures: `system` gives each test its own bus (port, namespace) and processes."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.harness import System


@pytest.fixture
def system(tmp_path: Path) -> Iterator[System]:
    s = System(tmp_path)
    try:
        yield s
    finally:
        s.close()
