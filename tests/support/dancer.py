"""The camera tests' real video: `examples/dancer.avi` (518x496, 25 frames/s, one person
dancing, full body in view) from the `musicalgestures` package on PyPI (GPL-3.0; not
committed). Fetched once with pip into `.placemate/cache/` and reused; a test skips, saying
why, only when the registry cannot be reached."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
CACHE = REPO / ".placemate" / "cache" / "musicalgestures"
VIDEO = CACHE / "dancer.avi"
MEMBER = "musicalgestures/examples/dancer.avi"
PACKAGE = "musicalgestures==1.32.0"


def dancer_video() -> Path:
    """The clip's path, fetching the package (about 26 MB) on first use."""
    if VIDEO.is_file():
        return VIDEO
    CACHE.mkdir(parents=True, exist_ok=True)
    done = subprocess.run(
        [sys.executable, "-m", "pip", "download", "-q", "--no-deps", PACKAGE, "-d", str(CACHE)],
        capture_output=True, text=True, timeout=300,
    )
    wheels = sorted(CACHE.glob("musicalgestures-*.whl"))
    if done.returncode != 0 or not wheels:
        pytest.skip(f"the test video needs {PACKAGE} from PyPI, which could not be fetched: "
                    f"{done.stderr.strip()[-300:]}")
    with zipfile.ZipFile(wheels[-1]) as whl:
        VIDEO.write_bytes(whl.read(MEMBER))
    wheels[-1].unlink()
    return VIDEO
