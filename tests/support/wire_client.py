"""A client of the robot written from docs/messages.md alone, as an outside developer would:
it imports zenoh, msgpack and the standard library, nothing of placemate. It joins the bus,
reads the scene (grid geometry and reachable cells) from the planner's queryable, starts
trials and plays the person: points at a goal and answers the robot's hovers."""

from __future__ import annotations

import json
import math
import queue
import threading
import time
from collections.abc import Callable
from typing import Any

import msgpack
import zenoh

Msg = dict[str, Any]


class TableGrid:
    """The cell <-> point mapping of a scene's `table` ("The grid" in the doc)."""

    def __init__(self, table: Msg, reachable: bytes | None) -> None:
        if table.get("order") != "row-major":
            raise ValueError(f"unknown cell order {table.get('order')!r}")
        self.gx, self.gy = table["grid"]
        self.origin = tuple(table["origin"])
        self.dx, self.dy = table["cell"]
        n = self.gx * self.gy
        self.reachable = [True] * n if reachable is None else [b == 1 for b in reachable]

    def centre(self, cell: tuple[int, int]) -> tuple[float, float]:
        ix, iy = cell
        return (self.origin[0] + (ix + 0.5) * self.dx, self.origin[1] + (iy + 0.5) * self.dy)

    def item(self, cell: tuple[int, int]) -> int:
        return cell[0] * self.gy + cell[1]

    def cell_of(self, xy: tuple[float, float]) -> tuple[int, int]:
        ix = min(max(math.floor((xy[0] - self.origin[0]) / self.dx), 0), self.gx - 1)
        iy = min(max(math.floor((xy[1] - self.origin[1]) / self.dy), 0), self.gy - 1)
        return (ix, iy)

    def cells(self) -> list[tuple[int, int]]:
        return [(ix, iy) for ix in range(self.gx) for iy in range(self.gy)]

    def can_reach(self, cell: tuple[int, int]) -> bool:
        return self.reachable[self.item(cell)]

    def nearest_reachable(self, cell: tuple[int, int]) -> tuple[int, int]:
        """Nearest between centres; of equal ones, the lowest item."""
        at = self.centre(cell)
        return min((c for c in self.cells() if self.can_reach(c)),
                   key=lambda c: (math.dist(self.centre(c), at), self.item(c)))


class RobotClient:
    def __init__(self, endpoint: str, ns: str, name: str) -> None:
        conf = zenoh.Config()
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
        conf.insert_json5("listen/endpoints", json.dumps(["tcp/127.0.0.1:0"]))
        conf.insert_json5("scouting/multicast/enabled", "false")
        self.session = zenoh.open(conf)
        self.ns = ns
        self.name = name
        self.seq = 0
        self.lock = threading.Lock()  # puts come from the pointing thread and the caller's
        self.subscribers: list[Any] = []

    def put(self, key: str, body: Msg) -> None:
        with self.lock:
            msg = {"v": 1, "stamp": time.time(), "src": self.name, "seq": self.seq, **body}
            self.seq += 1
            self.session.put(f"{self.ns}/{key}", msgpack.packb(msg, use_bin_type=True),
                             encoding=zenoh.Encoding("application/msgpack"))

    def ask(self, key: str, timeout: float = 5.0) -> Msg:
        """The first reply of a queryable (the scene, a process's stats)."""
        for reply in self.session.get(f"{self.ns}/{key}", timeout=timeout):
            if reply.ok is not None:
                out: Msg = msgpack.unpackb(reply.ok.payload.to_bytes(), raw=False)
                return out
        raise TimeoutError(f"no reply on {self.ns}/{key}")

    def watch(self, key: str) -> queue.Queue[Msg]:
        """Every message on `key` from now on, decoded."""
        box: queue.Queue[Msg] = queue.Queue()

        def on_sample(sample: zenoh.Sample) -> None:
            box.put(msgpack.unpackb(sample.payload.to_bytes(), raw=False))

        self.subscribers.append(self.session.declare_subscriber(f"{self.ns}/{key}", on_sample))
        return box

    def sees(self, process: str, timeout: float = 20.0) -> bool:
        """The process's liveliness token reaches this session within `timeout` (the bus
        routes to it); a subscriber with history sees a token declared before it."""
        seen = threading.Event()
        sub = self.session.liveliness().declare_subscriber(f"{self.ns}/alive/{process}",
                                                           lambda _sample: seen.set(), history=True)
        try:
            return seen.wait(timeout)
        finally:
            sub.undeclare()

    def grid(self) -> TableGrid:
        scene = self.ask("scene")
        return TableGrid(scene["table"], scene.get("reachable"))

    def close(self) -> None:
        for s in self.subscribers:
            s.undeclare()
        self.session.close()


class PointingArm:
    """The person's arm: points at `target` 20 times a second until stopped."""

    def __init__(self, client: RobotClient, target: tuple[float, float]) -> None:
        self.client = client
        self.target = target
        self.done = threading.Event()
        self.thread = threading.Thread(target=self.run, daemon=True)
        self.thread.start()

    def run(self) -> None:
        while not self.done.wait(0.05):  # the gesture's frame rate, not a synchronisation
            self.client.put("gesture/pointing", {"arm": "right", "origin": [1.6, 0.9, 1.3],
                                                 "target": list(self.target), "confidence": 0.9})

    def stop(self) -> None:
        self.done.set()
        self.thread.join()


def play_trial(client: RobotClient, trial: int, config: str, target: tuple[float, float],
               accept: Callable[[Msg], bool], timeout: float) -> tuple[Msg, list[Msg]]:
    """Start a trial, point at `target`, answer each hover yes if `accept(action)`, else no,
    until the trial ends: its end event and the actions of the trial."""
    actions = client.watch("planner/action")
    events = client.watch("trial/event")
    client.put("trial/control", {"cmd": "start", "trial": trial, "config": config, "task": "simple"})
    arm = PointingArm(client, target)
    seen: list[Msg] = []
    deadline = time.monotonic() + timeout
    try:
        while True:
            while not events.empty():
                e = events.get()
                if e["trial"] == trial and e["kind"] in ("placed", "aborted"):
                    return e, seen
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"trial {trial} did not end within {timeout} s; actions: {seen}")
            try:
                a = actions.get(timeout=min(left, 0.2))
            except queue.Empty:
                continue
            if a["trial"] != trial:
                continue
            seen.append(a)
            if a["kind"] == "hover":
                yes = accept(a)
                client.put("language/expression", {"text": "yes" if yes else "no", "affirm": yes})
    finally:
        arm.stop()
