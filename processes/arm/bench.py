"""`placemate bench arm`: IK solve time, clearance-map computation time, and how much
faster than real time a hover-and-place runs in DIRECT mode.

Each figure comes with its baseline measured in the same run: one plain pybullet IK
call (no iteration, no check), the cached map's load time, real time.

`placemate bench arm --driver franka` measures the same for the Franka against franky-sim
(started as a subprocess in its own process group on a free loopback address, stopped at
the end): hover-and-place wall time and the simulation's own time over wall time (the
simulator steps at 1 kHz of wall-clock time, so about 1x at best), the Franka model's IK
time, and its clearance map's time, on deploy/franka-sim.toml's table.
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


def bench(driver: str = "pybullet") -> dict[str, Any]:
    if driver == "franka":
        return bench_franka()
    if driver != "pybullet":
        raise ValueError(f"--driver must be pybullet or franka for the arm benchmark; got {driver!r}")
    return bench_pybullet()


def bench_pybullet() -> dict[str, Any]:
    import pybullet as pb

    from placemate.drivers.arm import PybulletArmConfig, make_arm
    from placemate.drivers.arm.clearance import compute_clearance, load_or_compute
    from placemate.drivers.arm.interface import MotionResult
    from placemate.drivers.arm.kinematics import ArmGeometry
    from placemate.drivers.arm.motion import motion_time
    from placemate.drivers.arm.sim import BaxterSim, down_orientation
    from placemate.runtime.config import SceneConfig, TableConfig
    from placemate.runtime.grid import Grid

    table, scene, geometry = TableConfig(), SceneConfig(), ArmGeometry()
    grid = Grid(table.size, table.grid)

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
            target = geometry.hover_point(grid.center(cells[int(i)]))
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
            xy = grid.center(cells[int(i)])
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


def bench_franka() -> dict[str, Any]:
    import os
    import signal
    import subprocess
    import sys

    import pybullet as pb

    from placemate.drivers.arm import FrankaArmConfig, make_arm
    from placemate.drivers.arm import franka_model as fm
    from placemate.drivers.arm.interface import MotionResult
    from placemate.drivers.arm.kinematics import ArmGeometry
    from placemate.processes.franka_sim.main import free_loopback
    from placemate.runtime.config import load_deploy
    from placemate.runtime.grid import Grid

    deploy = load_deploy("franka-sim")
    table, scene, geometry = deploy.table, deploy.scene, ArmGeometry()
    shipped: FrankaArmConfig = deploy.processes["arm"].driver_config
    mount = fm.Mount(shipped.mount, shipped.mount_yaw)
    grid = Grid(table.size, table.grid)

    t0 = time.perf_counter()
    clearance = fm.compute_clearance(table, scene, geometry, mount)
    clearance_s = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        fm.load_or_compute(table, scene, geometry, mount, Path(tmp))
        t0 = time.perf_counter()
        fm.load_or_compute(table, scene, geometry, mount, Path(tmp))
        cached_s = time.perf_counter() - t0
    print(f"franka clearance map ({table.grid[0]} x {table.grid[1]}): {clearance_s:.2f} s to compute, "
          f"{cached_s * 1000:.1f} ms from the cache ({clearance_s / cached_s:.0f}x); "
          f"{int(clearance.valid.sum())} cells valid ({100 * clearance.fraction:.1f}%)")

    cells = [(int(c[0]), int(c[1])) for c in np.argwhere(clearance.valid)]
    rng = np.random.default_rng(0)
    model = fm.FrankaModel(table, scene, mount)
    ours: list[float] = []
    plain: list[float] = []
    ok = 0
    try:
        seed = model.home_q
        for i in rng.integers(0, len(cells), IK_SAMPLES):
            target = geometry.hover_point(grid.center(cells[int(i)]))
            t0 = time.perf_counter()
            r = model.solve_ik(target, seed=seed)
            ours.append(time.perf_counter() - t0)
            ok += r.ok
            seed = r.q if r.ok else seed
            model.set_arm(seed)
            t0 = time.perf_counter()
            pb.calculateInverseKinematics(model.robot, model.tool_link, list(target), model.down(),
                                          physicsClientId=model.client)
            plain.append(time.perf_counter() - t0)
    finally:
        model.close()
    ik_p50 = _ms(ours, 0.5)
    print(f"franka IK (iterated, checked): p50 {ik_p50:.2f} ms, p95 {_ms(ours, 0.95):.2f} ms, "
          f"{ok}/{IK_SAMPLES} within 5 mm; baseline one pybullet call p50 {_ms(plain, 0.5):.2f} ms")

    host = free_loopback()
    server = subprocess.Popen([sys.executable, "-m", "placemate.processes.franka_sim.main", "--hostname", host],
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                              start_new_session=True, text=True)
    try:
        assert server.stdout is not None
        said = []
        for line in server.stdout:  # until its ready line (or its exit)
            said.append(line)
            if line.startswith("serving on"):
                break
        else:
            raise RuntimeError(f"franky-sim did not start (exit {server.wait()}): {''.join(said[-5:])}")
        config = FrankaArmConfig(hostname=host, connect_timeout=30.0, speed=shipped.speed, mount=shipped.mount,
                                 mount_yaw=shipped.mount_yaw)
        arm: Any = make_arm(config, table=table, scene=scene, geometry=geometry, run_dir=Path("."),
                            clearance=clearance)
        done: queue.Queue[MotionResult] = queue.Queue()
        wall_s = sim_s = 0.0
        errors: list[float] = []
        try:
            for i in rng.choice(len(cells), PLACE_CELLS, replace=False):
                xy = grid.center(cells[int(i)])
                sim_t0, t0 = arm.robot.state.time.to_sec(), time.perf_counter()
                arm.hover(xy, done.put)
                hovered = done.get(timeout=120)
                arm.place(xy, done.put)
                placed = done.get(timeout=120)
                wall_s += time.perf_counter() - t0
                sim_s += arm.robot.state.time.to_sec() - sim_t0
                if not (hovered.ok and placed.ok and placed.placed is not None):
                    raise RuntimeError(f"hover/place at {xy} failed: {hovered.error or placed.error}")
                errors.append(math.dist(placed.placed, xy))
                arm.move_to_neutral(done.put)
                done.get(timeout=120)
        finally:
            arm.close()
    finally:
        os.killpg(server.pid, signal.SIGTERM)
        try:
            server.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(server.pid, signal.SIGKILL)
            server.wait()
    speedup = sim_s / wall_s
    print(f"franka hover-and-place x{PLACE_CELLS} at speed {shipped.speed:g}: {wall_s:.1f} s wall, "
          f"{wall_s / PLACE_CELLS:.1f} s each; {sim_s:.1f} s simulated: {speedup:.2f}x real time "
          f"(the simulator's 1 kHz is paced to wall-clock time: 1x at best); placed within "
          f"{100 * max(errors):.2f} cm")
    return {"arm_franka": {"ik_p50_ms": round(ik_p50, 3), "clearance_s": round(clearance_s, 3),
                           "hover_place_s": round(wall_s / PLACE_CELLS, 2), "speedup": round(speedup, 3),
                           "valid_fraction": round(clearance.fraction, 4),
                           "placed_max_cm": round(100 * max(errors), 2)}}
