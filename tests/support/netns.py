"""Two network namespaces joined by a veth pair: two "hosts" on one machine, for tests.

Names are unique per test run (they carry the pid and a random tag), so concurrent runs
never meet; each namespace has its own network stack, so the fixed addresses
10.77.0.1/24 and 10.77.0.2/24 (and any port) are private to the run. `close()` deletes
both namespaces (which destroys the veth pair); namespaces left behind by a run that was
killed are deleted by the next run. Needs root (`ip netns`); `unavailable()` says why not.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import subprocess
import uuid
from collections.abc import Iterator, Sequence

PREFIX = "pmtest"
ADDRESSES = ("10.77.0.1", "10.77.0.2")
_NAME = re.compile(rf"^{PREFIX}-(\d+)-[0-9a-f]+-\w+$")


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10)
    if check and proc.returncode != 0:
        raise RuntimeError(f"`ip {' '.join(args)}` failed ({proc.returncode}): {proc.stderr.strip()}")
    return proc


def _namespaces() -> list[str]:
    out = _ip("netns", "list", check=False).stdout
    return [line.split()[0] for line in out.splitlines() if line.strip()]


def _pid_running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _kill_inside(name: str) -> None:
    for pid in _ip("netns", "pids", name, check=False).stdout.split():
        with contextlib.suppress(ProcessLookupError, ValueError):
            os.kill(int(pid), signal.SIGKILL)


def delete_stale() -> None:
    """Delete namespaces of earlier runs whose test process is gone (a run killed with -9),
    and what that run left running inside them."""
    for name in _namespaces():
        m = _NAME.match(name)
        if m and not _pid_running(int(m.group(1))):
            _kill_inside(name)
            _ip("netns", "delete", name, check=False)


def unavailable() -> str | None:
    """Why network namespaces cannot be used here, or None if they can."""
    if shutil.which("ip") is None:
        return "the `ip` tool (iproute2) is not installed"
    if os.geteuid() != 0:
        return "creating network namespaces needs root (`ip netns add`)"
    probe = f"{PREFIX}-{os.getpid()}-{uuid.uuid4().hex[:6]}-probe"
    made = _ip("netns", "add", probe, check=False)
    if made.returncode != 0:
        return f"`ip netns add` is not permitted here: {made.stderr.strip()}"
    try:
        ran = subprocess.run(["ip", "netns", "exec", probe, "true"], capture_output=True, text=True, timeout=10)
    finally:
        _ip("netns", "delete", probe, check=False)
    if ran.returncode != 0:
        return f"`ip netns exec` is not permitted here: {ran.stderr.strip()}"
    return None


class HostPair:
    """Namespaces `hosts[0]` (ADDRESSES[0]) and `hosts[1]` (ADDRESSES[1]) on one veth link."""

    def __init__(self, labels: tuple[str, str] = ("a", "b")) -> None:
        tag = uuid.uuid4().hex[:6]
        self.labels = labels
        self.hosts = tuple(f"{PREFIX}-{os.getpid()}-{tag}-{label}" for label in labels)
        # Interface names are limited to 15 characters.
        self.links = (f"pm{tag}a", f"pm{tag}b")
        self.addresses = ADDRESSES
        self._made: list[str] = []

    def ns(self, label: str) -> str:
        return self.hosts[self.labels.index(label)]

    def create(self) -> None:
        delete_stale()
        try:
            for host in self.hosts:
                _ip("netns", "add", host)
                self._made.append(host)
            _ip("link", "add", self.links[0], "type", "veth", "peer", "name", self.links[1])
            for host, link, addr in zip(self.hosts, self.links, self.addresses, strict=True):
                _ip("link", "set", link, "netns", host)
                _ip("-n", host, "addr", "add", f"{addr}/24", "dev", link)
                _ip("-n", host, "link", "set", "lo", "up")
                _ip("-n", host, "link", "set", link, "up")
        except BaseException:
            self.close()
            raise

    def set_link(self, up: bool) -> None:
        """Cut (or restore) the link: both ends down, as when a cable is pulled."""
        for host, link in zip(self.hosts, self.links, strict=True):
            _ip("-n", host, "link", "set", link, "up" if up else "down")

    def command(self, label: str, argv: Sequence[str]) -> list[str]:
        """argv run inside the namespace of `label`."""
        return ["ip", "netns", "exec", self.ns(label), *argv]

    def close(self) -> None:
        # A namespace outlives its name while a process uses it: kill what is left in it
        # (all started by this run; callers stop their processes politely first).
        for host in self._made:
            _kill_inside(host)
        for host in self._made:
            _ip("netns", "delete", host, check=False)
        self._made.clear()
        # The veth pair dies with its namespaces; this only matters if create() failed
        # between making the pair and moving it.
        _ip("link", "delete", self.links[0], check=False)


@contextlib.contextmanager
def host_pair(labels: tuple[str, str] = ("a", "b")) -> Iterator[HostPair]:
    pair = HostPair(labels)
    pair.create()
    try:
        yield pair
    finally:
        pair.close()
