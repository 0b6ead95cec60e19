"""Shared fixtures and the test layers.

`system` gives each test its own bus (port, namespace) and processes. A test's layer is its
folder: `unit/` (pure logic, no bus), `integration/` (one process on a real bus) and `system/`
(the whole robot); the folder sets the marker, so `-m unit` runs the fast layer alone.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.support.harness import System

LAYERS = ("unit", "integration", "system")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    root = Path(__file__).parent
    for item in items:
        layer = item.path.relative_to(root).parts[0]
        if layer in LAYERS:
            item.add_marker(getattr(pytest.mark, layer))


@pytest.fixture
def system(tmp_path: Path) -> Iterator[System]:
    s = System(tmp_path)
    try:
        yield s
    finally:
        s.close()
