"""The `franka_sim` process: a simulated Franka FR3 for the `franka` arm driver.

It runs franky-sim's MuJoCo FR3 (`pip install franky-sim`) and serves libfranka's network
protocol on `hostname`, a loopback address, at libfranka's fixed ports (1337 for the
robot, 1338 for the gripper), stepped at 1 kHz of wall-clock time as a real arm is. A
deploy file lists it beside the arm (`deploy/franka-sim.toml`), so the supervisor starts,
watches and stops it like any process; the arm driver connects to the same hostname.

Nothing leaves loopback: franky-sim binds its robot state sockets to every interface,
so this process binds them to `hostname` instead (see `_LoopbackSockets`).
"""

from __future__ import annotations

import argparse
import ipaddress
import os
import random
import socket
import sys
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

from placemate.runtime.process import Context, ProcessSpec, Shutdown, Stop, block_stop_signals

LIBFRANKA_PORTS = (1337, 1338)  # the robot's and the gripper's


@dataclass(frozen=True)
class FrankaSimOptions:
    """hostname: the loopback address (127.x.y.z) to serve the arm on; several simulated
    arms on one machine each take their own address, as the ports are libfranka's."""

    hostname: str = "127.0.0.2"

    def __post_init__(self) -> None:
        try:
            loopback = ipaddress.ip_address(self.hostname).is_loopback
        except ValueError:
            loopback = False
        if not loopback or ":" in self.hostname:
            raise ValueError(f"hostname must be an IPv4 loopback address such as \"127.0.0.2\"; got {self.hostname!r}")


def free_loopback() -> str:
    """A 127.x.y.z address whose libfranka ports (1337, 1338) are free: the ports are fixed,
    so every simulated arm on one machine takes its own loopback address."""
    rng = random.Random()
    for _ in range(50):
        host = f"127.{rng.randint(1, 254)}.{rng.randint(0, 255)}.{rng.randint(1, 254)}"
        try:
            for port in LIBFRANKA_PORTS:
                with socket.socket() as s:
                    s.bind((host, port))
        except OSError:
            continue
        return host
    raise RuntimeError("no free loopback address for a simulated arm")


def loopback_sockets(hostname: str) -> Any:
    """The `socket` module as franky-sim's server sees it, with binds to 0.0.0.0 kept on `hostname`."""

    class LoopbackSocket(socket.socket):
        def bind(self, address: Any) -> None:
            if isinstance(address, tuple) and address[0] in ("0.0.0.0", ""):
                address = (hostname, *address[1:])
            super().bind(address)

    names = {n: getattr(socket, n) for n in dir(socket) if not n.startswith("__")}
    return SimpleNamespace(**{**names, "socket": LoopbackSocket})


def serve(hostname: str) -> Stop:
    """Start the simulated FR3 serving on `hostname`; returns the function that stops it."""
    try:
        import franky_sim
        from franky_sim import franka_server
        from franky_sim.mujoco_simulator import MujocoSimulator
    except ImportError as e:
        raise RuntimeError(f"the franka_sim process needs franky-sim: pip install franky-sim ({e})") from e
    franka_server.socket = loopback_sockets(hostname)
    sim = MujocoSimulator(enable_visualization=False)
    sim.init()
    sim.add_robot()
    server = franky_sim.SimulationServer(sim, hostname_candidates=[hostname])
    try:
        server.init()
    except OSError as e:
        sim.cleanup()
        raise RuntimeError(f"hostname {hostname}: cannot serve the simulated arm there ({e}); "
                           "is another franka_sim (or a process on ports 1337/1338) using it?") from e
    server.run_async()

    def stop() -> None:
        server.cleanup()
        sim.cleanup()

    return stop


def start(ctx: Context) -> Stop | None:
    opts: FrankaSimOptions = ctx.options
    stop = serve(opts.hostname)
    ctx.log.info("simulated FR3 (MuJoCo) serving libfranka's protocol on %s:1337", opts.hostname)
    return stop


def main(argv: Sequence[str] | None = None) -> int:
    """The simulator alone, without the bus (the arm benchmark runs it like this)."""
    p = argparse.ArgumentParser(prog="python -m placemate.processes.franka_sim.main",
                                description="serve a simulated FR3 on a loopback address until SIGTERM or until "
                                            "its parent exits")
    p.add_argument("--hostname", default=FrankaSimOptions.hostname)
    a = p.parse_args(argv)
    try:
        opts = FrankaSimOptions(a.hostname)
    except ValueError as e:
        print(f"bad --hostname: {e}", file=sys.stderr)
        return 2
    block_stop_signals()
    done = threading.Event()
    # SIGTERM, SIGINT or the caller's death (a killed benchmark) ends it: never an orphan
    Shutdown(done.set, parent_pid=os.getppid())
    stop = serve(opts.hostname)
    print(f"serving on {opts.hostname}", flush=True)
    done.wait()
    stop()
    return 0


SPEC = ProcessSpec(options=FrankaSimOptions, drivers={}, start=start)

if __name__ == "__main__":
    sys.exit(main())
