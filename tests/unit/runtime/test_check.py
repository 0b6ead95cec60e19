"""`placemate check` finds what `up` would fail on (exit 2 naming the key and the fix),
before anything starts: missing files and folders, unusable folders, endpoints that are
malformed or whose ports are taken, wildcard names, out-of-range numbers, oversized grids;
and it warns about serving on every interface or linking off the machine without TLS.
tests/integration/test_up_refuses.py runs `up` on the same files."""

from __future__ import annotations

import socket
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.support.harness import REPO, free_port, to_toml

pytestmark = pytest.mark.timeout(120)


def good(tmp: Path) -> dict[str, Any]:
    """A deploy file that checks clean: the robot's processes, loopback, free ports."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    return {
        "bus": {"connect": [endpoint], "router_listen": [endpoint]},
        "robot": {"name": "checked"},
        "processes": {
            "planner": {},
            "tracking": {"driver": "sim"},
            "speech": {"driver": "sim"},
            "arm": {"driver": "file", "cache_dir": str(tmp / "cache")},
            "face": {"driver": "web", "bind": "127.0.0.1", "port": 0},
        },
    }


@pytest.fixture
def listening() -> Iterator[Callable[[], int]]:
    """Ports some other program listens on (for as long as the test runs)."""
    held: list[socket.socket] = []

    def take() -> int:
        s = socket.socket()
        s.bind(("127.0.0.1", 0))
        s.listen()
        held.append(s)
        return int(s.getsockname()[1])

    yield take
    for s in held:
        s.close()


def _file_under_file(tmp: Path) -> str:
    (tmp / "a-file").write_text("not a folder")
    return str(tmp / "a-file" / "cache")


# name -> (change to the good deploy file, the key named, words of the message)
BAD: dict[str, tuple[Callable[[dict[str, Any], Path, Callable[[], int]], None], str, str]] = {
    "tls_dir missing": (lambda d, t, _: d["bus"].update(
        mode="client", listen=[], connect=[f"tls/127.0.0.1:{free_port()}"],
        router_listen=[f"tls/127.0.0.1:{free_port()}"], tls_dir=str(t / "no-certs")),
        "bus.tls_dir", "placemate certs"),
    "kinect file missing": (lambda d, t, _: d["processes"]["tracking"].update(driver="file", path=str(t / "no.mcap")),
                            "processes.tracking.path", "not found"),
    "cache_dir unusable": (lambda d, t, _: d["processes"]["arm"].update(cache_dir=_file_under_file(t)),
                           "processes.arm.cache_dir", "not a folder"),
    "router port in use": (lambda d, t, take: d["bus"].update(
        router_listen=[f"tcp/127.0.0.1:{(p := take())}"], connect=[f"tcp/127.0.0.1:{p}"]),
        "bus.router_listen", "in use"),
    "router endpoint malformed": (lambda d, t, _: d["bus"].update(router_listen=["hello"]),
                                  "bus.router_listen[0]", "PROTOCOL/HOST:PORT"),
    "face port in use": (lambda d, t, take: d["processes"]["face"].update(port=take()),
                         "processes.face.port", "in use"),
    "wildcard robot name": (lambda d, t, _: d["robot"].update(name="**"), "robot.name", "wildcards"),
    "grid too large": (lambda d, t, _: d.update(table={"grid": [3000, 3000]}), "table.grid", "coarser grid"),
    "negative max_restarts": (lambda d, t, _: d["processes"]["arm"].update(max_restarts=-1),
                              "processes.arm.max_restarts", ">= 0"),
    "negative restart_delay": (lambda d, t, _: d["processes"]["planner"].update(restart_delay=-0.5),
                               "processes.planner.restart_delay", ">= 0"),
}


def write_bad(case: str, tmp: Path, take: Callable[[], int]) -> Path:
    d = good(tmp)
    BAD[case][0](d, tmp, take)
    path = tmp / "deploy.toml"
    path.write_text(to_toml(d))
    return path


def placemate(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "placemate.app.cli", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=90)


def test_the_good_file_checks_clean(tmp_path: Path) -> None:
    path = tmp_path / "deploy.toml"
    path.write_text(to_toml(good(tmp_path)))
    res = placemate("check", str(path))
    assert res.returncode == 0, res.stderr
    assert "warning" not in res.stderr, res.stderr
    assert not (tmp_path / "cache").exists(), "check made a folder"


@pytest.mark.parametrize("case", sorted(BAD))
def test_check_exits_2_naming_the_key(case: str, tmp_path: Path, listening: Callable[[], int]) -> None:
    res = placemate("check", str(write_bad(case, tmp_path, listening)))
    _, key, words = BAD[case]
    assert res.returncode == 2, (res.stdout, res.stderr)
    assert f"{key}:" in res.stderr and words in res.stderr, res.stderr
    assert "Traceback" not in res.stderr


@pytest.mark.parametrize(("change", "key", "words"), [
    ({"processes": {"face": {"bind": "0.0.0.0"}}}, "processes.face.bind", "every network"),
    ({"bus": {"connect": ["ws/192.0.2.9:7447"], "listen": ["ws/127.0.0.1:0"]}}, "bus.connect[0]", "TLS"),
])
def test_check_warns_but_passes(change: dict[str, Any], key: str, words: str, tmp_path: Path) -> None:
    d = good(tmp_path)
    for section, table in change.items():
        for k, v in table.items():
            if isinstance(v, dict):
                d[section][k].update(v)
            else:
                d[section][k] = v
    path = tmp_path / "deploy.toml"
    path.write_text(to_toml(d))
    res = placemate("check", str(path))
    assert res.returncode == 0, res.stderr
    warnings = [line for line in res.stderr.splitlines() if "warning:" in line]
    assert any(f"{key}:" in w and words in w for w in warnings), res.stderr
