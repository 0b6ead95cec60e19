"""The viz process on a real bus: a Foxglove WebSocket client sees its channels and decodes
what the bus carried; a port in use is a clear error at start."""

from __future__ import annotations

import socket

import numpy as np
import pytest

from placemate.runtime.messages import Belief, Pointing
from tests.support.foxglove import FoxgloveClient, grid_cells
from tests.support.harness import System

pytestmark = pytest.mark.timeout(60)


def _belief() -> Belief:
    p = np.random.default_rng(4).random((9, 15)).astype("<f4")
    p /= p.sum()
    i = int(np.argmax(p))
    return Belief(trial=1, step=0, shape=(9, 15), probs=p.tobytes(), argmax=(i // 15, i % 15),
                  p_max=float(p.max()), entropy=4.0, confusion=100, committed=False)


def test_a_viewer_decodes_the_grid_and_the_ray_the_bus_carried(system: System) -> None:
    system.deploy["processes"]["viz"] = {"port": 0}
    system.start("viz")
    system.open()
    system.wait_alive("viz")
    viewer = FoxgloveClient((system.run_dir / "viz.url").read_text().strip())
    try:
        viewer.subscribe(["/scene", "/tf", "/belief"])  # all advertised from the start
        viewer.wait(lambda: {"kinect", "robot_base"} <= {t.child_frame_id for t in viewer.messages.get("/tf", [])})
        belief, pointing = _belief(), Pointing(arm="right", origin=(0.9, 0.5, 0.4), target=(0.4, 0.7), confidence=0.9)
        system.publish(belief)
        system.publish(pointing)
        viewer.wait(lambda: bool(viewer.messages.get("/belief")))
        viewer.wait(lambda: any(e.id == "pointing" for u in viewer.messages.get("/scene", []) for e in u.entities))
    finally:
        viewer.close()
    assert np.array_equal(grid_cells(viewer.messages["/belief"][0]),
                          np.frombuffer(belief.probs, dtype="<f4").reshape(9, 15))
    ray = next(e for u in viewer.messages["/scene"] for e in u.entities if e.id == "pointing")
    end = ray.lines[0].points[-1]
    assert (end.x, end.y, end.z) == pytest.approx((0.4, 0.7, 0.0))


def test_a_port_in_use_is_named_at_start(system: System) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        system.deploy["processes"]["viz"] = {"port": taken.getsockname()[1]}
        proc = system.start("viz")
        assert proc.wait(timeout=30) != 0
    log = system.logs["viz"].read_text()
    assert "port: cannot listen on 127.0.0.1" in log and "choose another port" in log
