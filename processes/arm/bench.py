"""`placemate bench arm`: IK solve time, clearance-map computation time, and how much
faster than real time a hover-and-place runs in DIRECT mode.

Each figure comes with its baseline measured in the same run: one plain pybullet IK
call (no iteration, no check), the cached map's load time, real time.
"""

from __future__ import annotations

import math
import queue
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

IK_SAMPLES = 200
PLACE_CELLS = 5


def _ms(seconds: list[float], q: float) -> float:
    return 1000.0 * float(np.quantile(np.array(seconds), q))


def bench() -> dict[str, Any]:
    import pybullet as pb

    from placemate.drivers.arm import PybulletArmConfig, make_arm
    from placemate.drivers.arm.clearance import cell_center, compute_clearance, load_or_compute
    from placemate.drivers.arm.interface import MotionResult
    from placemate.drivers.arm.kinematics import ArmGeometry
    from placemate.drivers.arm.motion import motion_time
    from placemate.drivers.arm.sim import BaxterSim, down_orientation
    from placemate.runtime.config import SceneConfig, TableConfig

    table, scene, geometry = TableConfig(), SceneConfig(), ArmGeometry()

    # --- clearance map: computed from scratch, then loaded from the cache ---
    t0 = time.perf_counter()
    clearance = compute_clearance(table, scene, geometry)
    clearance_s = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        load_or_compute(table, scene, geometry, Path(tmp))
        t0 = time.perf_counter()
        load_or_compute(table, scene, geometry, Path(tmp))
        cached_s = time.perf_counter() - t0
    fraction = clearance.fraction
    print(f"clearance map ({table.grid[0]} x {table.grid[1]}): {clearance_s:.2f} s to compute "
          f"(target <= 3 s), {cached_s * 1000:.1f} ms from the cache ({clearance_s / cached_s:.0f}x); "
          f"{int(clearance.valid.sum())} cells valid ({100 * fraction:.1f}%)")

    # --- IK: hover points of valid cells, seeded from the previous pose like the driver ---
    world = BaxterSim(table, scene, geometry)
    cells = [(int(c[0]), int(c[1])) for c in np.argwhere(clearance.valid)]
    rng = np.random.default_rng(0)
    ours: list[float] = []
    plain: list[float] = []
    plain_err: list[float] = []
    ok = 0
    try:
        seed = world.home_pose
        for i in rng.integers(0, len(cells), IK_SAMPLES):
            target = geometry.hover_point(cell_center(table, cells[int(i)]))
            t0 = time.perf_counter()
            r = world.solve_ik(target, seed=seed)
            ours.append(time.perf_counter() - t0)
            ok += r.ok
            if r.ok:
                seed = r.q
            world.set_arm(seed)
            t0 = time.perf_counter()
            sol = pb.calculateInverseKinematics(world.robot, world.ee_link, list(target),
                                                down_orientation(world.ik_settings.yaw),
                                                physicsClientId=world.client)
            plain.append(time.perf_counter() - t0)
            world.set_arm(np.array(sol)[world.ik_slots])
            plain_err.append(math.dist(world.endpoint()[0], target))
            world.set_arm(seed)
    finally:
        world.close()
    ik_p50 = _ms(ours, 0.5)
    print(f"IK (iterated, checked): p50 {ik_p50:.2f} ms, p95 {_ms(ours, 0.95):.2f} ms "
          f"(target p50 <= 2 ms), {ok}/{IK_SAMPLES} within 5 mm")
    print(f"  baseline, one default pybullet call: p50 {_ms(plain, 0.5):.2f} ms "
          f"({ik_p50 / _ms(plain, 0.5):.1f}x the time), median error "
          f"{1000 * statistics.median(plain_err):.1f} mm")

    # --- hover-and-place in DIRECT mode, unthrottled, vs the simulated (real) time ---
    arm = make_arm(PybulletArmConfig(time_scale=1e9), table=table, scene=scene,
                   geometry=geometry, run_dir=Path("."), clearance=clearance)
    done: queue.Queue[MotionResult] = queue.Queue()
    sim_s = wall_s = model_s = 0.0
    errors: list[float] = []
    try:
        for i in rng.choice(len(cells), PLACE_CELLS, replace=False):
            xy = cell_center(table, cells[int(i)])
            start = arm.endpoint_pose()[0]
            t0 = time.perf_counter()
            arm.hover(xy, done.put)
            hovered = done.get(timeout=60)
            arm.place(xy, done.put)
            placed = done.get(timeout=60)
            wall_s += time.perf_counter() - t0
            sim_s += hovered.duration + placed.duration
            model_s += motion_time("hover", start, geometry.hover_point(xy)) + motion_time(
                "place", geometry.hover_point(xy), geometry.hover_point(xy))
            if placed.placed is not None:
                errors.append(math.dist(placed.placed, xy))
            arm.move_to_neutral(done.put)
            done.get(timeout=60)
    finally:
        arm.close()
    speedup = sim_s / wall_s
    print(f"hover-and-place x{PLACE_CELLS}: {sim_s:.1f} s simulated in {wall_s:.2f} s wall: "
          f"{speedup:.0f}x real time (target >= 10); placed within "
          f"{100 * max(errors):.2f} cm; motion model / pybullet time = {model_s / sim_s:.2f}")
    return {"arm": {"ik_p50_ms": round(ik_p50, 3), "clearance_s": round(clearance_s, 3),
                    "speedup": round(speedup, 1), "valid_fraction": round(fraction, 4),
                    "model_ratio": round(model_s / sim_s, 3)}}
