"""Deploy files: validation names the bad key and what is allowed; --set overrides any key."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from placemate.runtime.config import ConfigError, load_deploy, parse_deploy
from tests.support.harness import REPO, TESTNODE, free_port

GOOD = """
[bus]
connect = ["tcp/127.0.0.1:7999"]
router_listen = ["tcp/127.0.0.1:7999"]

[robot]
name = "baxter"

[processes.testnode]
module = "tests.support.testnode"
restart = "always"
max_restarts = 3
echo = false
"""


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "deploy.toml"
    p.write_text(text)
    return p


def test_good_file_loads(tmp_path: Path) -> None:
    d = load_deploy(write(tmp_path, GOOD))
    assert d.ns == "placemate/baxter"
    node = d.processes["testnode"]
    assert node.restart.restart == "always" and node.restart.max_restarts == 3
    assert node.options.echo is False
    assert d.table.grid == (9, 15) and d.bus.multicast is False


@pytest.mark.parametrize(
    ("raw", "key", "hint"),
    [
        ({"bus": {"mdoe": "peer"}}, "bus.mdoe", "allowed here"),
        ({"bus": {"mode": "satellite"}}, "bus", "peer, client, router"),
        ({"bus": {"multicast": "yes"}}, "bus.multicast", "true or false"),
        ({"table": {"grid": [9]}}, "table.grid", "2 items"),
        ({"table": {"size": [1.0, -1.0]}}, "table.size", "positive"),
        ({"processes": {"testnode": {"module": TESTNODE, "restart": "sometimes"}}}, "processes.testnode.restart",
         "on-failure"),
        ({"processes": {"testnode": {"module": TESTNODE, "colour": 3}}}, "processes.testnode.colour", "allowed here"),
        ({"processes": {"testnode": {"module": TESTNODE, "driver": "x"}}}, "processes.testnode.driver", "no drivers"),
        ({"processes": {"gripperd": {}}}, "processes.gripperd", "known:"),
        ({"sensors": {}}, "sensors", "allowed: bus"),
        ({"processes": {"testnode": {"module": TESTNODE, "max_restarts": 2.5}}}, "processes.testnode.max_restarts",
         "integer"),
    ],
)
def test_bad_keys_are_named(raw: dict[str, object], key: str, hint: str) -> None:
    with pytest.raises(ConfigError) as e:
        parse_deploy(raw)
    assert e.value.key == key
    assert hint in str(e.value)


def test_set_overrides_any_key(tmp_path: Path) -> None:
    p = write(tmp_path, GOOD)
    d = load_deploy(p, ["processes.testnode.echo=true", "robot.name=pr2", "table.grid=[4, 5]"])
    assert d.processes["testnode"].options.echo is True
    assert d.ns == "placemate/pr2"
    assert d.table.grid == (4, 5)


def run_check(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "placemate.app.cli", "check", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=60)


def test_check_command_exit_codes(tmp_path: Path) -> None:
    p = write(tmp_path, GOOD)
    ok = run_check(str(p))
    assert ok.returncode == 0, ok.stderr
    bad = run_check(str(p), "--set", "processes.testnode.restart=sometimes")
    assert bad.returncode == 2
    assert "restart" in bad.stderr and "on-failure" in bad.stderr
    broken = write(tmp_path, GOOD + "\n[processes.testnode.oops\n")
    res = run_check(str(broken))
    assert res.returncode == 2 and "not valid TOML" in res.stderr


def test_shipped_deploy_files_check(tmp_path: Path) -> None:
    """Given what they need on this machine (certificates, free ports, the host to run as),
    the shipped files check clean; two-host.toml is warned about its links without TLS."""
    from placemate.app.certs import generate

    generate(tmp_path / "certs", ["supervisor", "operator", "planner", "tracking", "speech", "arm", "face"])
    given = {"secure.toml": ["--set", f"bus.tls_dir={tmp_path / 'certs'}"], "two-host.toml": ["--host", "body"]}
    for p in sorted((REPO / "deploy").glob("*.toml")):
        port = free_port()
        args = ["--set", "processes.face.port=0"] if "face" in load_deploy(p).processes else []
        if p.name != "two-host.toml":
            proto = "tls" if p.name == "secure.toml" else "tcp"
            endpoint = f'["{proto}/127.0.0.1:{port}"]'
            args += ["--set", f"bus.router_listen={endpoint}", "--set", f"bus.connect={endpoint}"]
        res = run_check(str(p), *args, *given.get(p.name, []))
        assert res.returncode == 0, f"{p.name}: {res.stderr}"
        warnings = [line for line in res.stderr.splitlines() if "warning" in line]
        if p.name == "two-host.toml":
            assert warnings and all("without encryption" in w for w in warnings), res.stderr
        else:
            assert not warnings, f"{p.name}: {res.stderr}"


def test_tcp_endpoints_off_loopback_are_warned_about(tmp_path: Path) -> None:
    """A tcp/ link between hosts lingers 10 s when cut (docs/two-hosts.md): the deploy file
    still loads, and `check` names the key and the ws/ endpoint to use instead."""
    p = write(tmp_path, GOOD)
    res = run_check(str(p), "--set", 'bus.connect=["tcp/10.0.0.5:7447"]', "--set", 'bus.listen=["tcp/127.0.0.1:0"]')
    assert res.returncode == 0, res.stderr
    warnings = [line for line in res.stderr.splitlines() if "warning" in line]
    assert len(warnings) == 2, res.stderr  # the linger, and no TLS
    assert any("bus.connect" in w and "ws/10.0.0.5:7447" in w for w in warnings), warnings


def test_bundled_deploy_files_are_found_by_name(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)  # nowhere near a checkout's deploy/
    sim = load_deploy("sim")
    assert Path(sim.source).name == "sim.toml" and Path(sim.source).is_absolute()
    assert set(sim.processes) == {"planner", "tracking", "speech", "arm", "face"}
    with pytest.raises(ConfigError, match="bundled: .*sim"):
        load_deploy("simm")


def test_relative_paths_resolve_beside_the_deploy_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """An input file the deploy file names is found beside it from any directory; one given
    with --set is relative to where the command runs; outputs stay inside the run folder."""
    replay = load_deploy("replay")
    folder = Path(replay.source).parent
    assert replay.processes["tracking"].driver_config.path == str(folder / "recordings" / "person.mcap")
    assert Path(replay.processes["speech"].driver_config.path).is_file()
    assert replay.processes["arm"].driver_config.path == "arm-commands.jsonl"
    monkeypatch.chdir(tmp_path)
    mine = load_deploy("replay", ["processes.tracking.path=my.mcap"])
    assert mine.processes["tracking"].driver_config.path == str(tmp_path / "my.mcap")


def test_a_process_from_another_module(tmp_path: Path) -> None:
    d = load_deploy(write(tmp_path, GOOD))
    assert d.processes["testnode"].module == TESTNODE
    with pytest.raises(ConfigError) as e:
        parse_deploy({"processes": {"gripper": {"module": "no_such_package.gripper"}}})
    assert e.value.key == "processes.gripper.module" and "cannot import" in str(e.value)
