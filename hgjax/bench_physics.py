"""`hgjax bench --physics`: physics-sensing trials through hgjax against MuJoCo C's
multithreaded `mujoco.rollout` of the same model, on all cores of the same machine.

What is compared. hgjax runs whole trials of `sweeps/physics.toml`'s concave-cube
physics experiment (an evenly spread subset) as one batch on the default device: the
first touch, the probes as guarded servo motion, the hold test. Its steps are the
trials' simulated time over the timestep (the search only: a failed probe's return and
the hold test's pushes are not simulated time, so this undercounts hgjax's steps). MuJoCo
C steps the same `MjModel` (`scenes.physics.physics_model` of the shipped pieces), one
rollout per trial from the trial's object pose, for the hgjax trials' mean number of
steps, under open-loop servo setpoints: the open hand closing toward the other finger
over the first half, pressing there for the rest; so its fingertips meet the object as a
search's do, but nothing decides anything. C's trials/s is those rollouts per second.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import jax
import mujoco
import numpy as np
from mujoco import rollout

from hgjax.host import program
from hgjax.host.columns import result_columns, trial_inputs
from hgjax.host.sweep import expand, load_sweep
from scenes import decompose
from scenes.physics import TIMESTEP, physics_model
from scenes.scene import FINGERS, OPEN_TIP, build_scene, dls_ik, hand_info, hand_model, open_pose

SWEEP = Path(__file__).resolve().parent.parent / "sweeps" / "physics.toml"
EXPERIMENT = "concave_cube_physics"
C_CHUNK = 64
"""Rollouts per `mujoco.rollout` call: bounds the states it returns (chunk × steps × nstate)."""


def trials(n: int):
    """The experiment's sweep, and `n` of its trials evenly spread."""
    sweep = load_sweep(SWEEP)
    rows = expand(sweep)
    rows = rows[rows["experiment"] == EXPERIMENT].reset_index(drop=True)
    pick = np.linspace(0, len(rows) - 1, min(n, len(rows))).round().astype(int)
    return next(e for e in sweep.experiments if e.id == EXPERIMENT), rows.iloc[pick]


def run_hgjax(exp, rows, device):
    """(results table, wall s after compile, compile s, simulated steps) on `device`."""
    params = exp.params()
    with jax.default_device(device):
        scene = build_scene(exp.objects[0])
        model = program.make_model([device], [scene], coacd=exp.coacd())
        inputs = trial_inputs(rows, len(rows))
        compiled = program.Program([device], model, params, inputs)
        compiled(model, params, inputs)  # warm: the first call moves the constants
        t0 = time.perf_counter()
        res = compiled(model, params, inputs)
        wall = time.perf_counter() - t0
    cols = result_columns(res, len(rows))
    steps = float(np.sum(cols["time_s"]) / TIMESTEP)
    return cols, wall, compiled.compile_s, steps


def closing_setpoints(nu: int, nstep: int) -> np.ndarray:
    """(nstep, nu) servo setpoints: the open hand to its fingertips at x = 0 over the first
    half (MuJoCo C's IK), then held there."""
    m = hand_model()
    start = open_pose()
    targets = np.array([OPEN_TIP * [0.0, 1, 1] for _ in FINGERS])
    end = dls_ik(m, mujoco.MjData(m), hand_info(m), start, targets, iterations=50, damping=1e-3)
    ramp = np.clip(np.arange(nstep) / max(nstep // 2, 1), 0.0, 1.0)[:, None]
    return (start + ramp * (end - start))[:, :nu]


def run_c(mj_model, rows, nstep: int, threads: int) -> float:
    """Wall seconds of one rollout per trial of `rows` (its object pose), `nstep` steps."""
    data = mujoco.MjData(mj_model)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    starts = []
    for _, r in rows.iterrows():
        mujoco.mj_resetData(mj_model, data)
        data.qpos[: len(open_pose())] = open_pose()
        data.qpos[-7:] = [r.pos_x, r.pos_y, r.pos_z, r.quat_w, r.quat_x, r.quat_y, r.quat_z]
        state = np.empty(mujoco.mj_stateSize(mj_model, spec))
        mujoco.mj_getState(mj_model, data, state, spec)
        starts.append(state)
    starts = np.array(starts)
    control = np.broadcast_to(closing_setpoints(mj_model.nu, nstep), (C_CHUNK, nstep, mj_model.nu))
    datas = [mujoco.MjData(mj_model) for _ in range(threads)]
    with rollout.Rollout(nthread=threads) as pool:
        t0 = time.perf_counter()
        for i in range(0, len(starts), C_CHUNK):
            chunk = starts[i : i + C_CHUNK]
            pool.rollout(mj_model, datas, chunk, np.ascontiguousarray(control[: len(chunk)]))
        return time.perf_counter() - t0


def main(n: int) -> list[dict]:
    """Both paths on `n` trials; prints the table and returns its rows."""
    exp, rows = trials(n)
    device = jax.devices()[0]
    cores = os.cpu_count() or 1
    print(f"bench --physics: {EXPERIMENT}, {len(rows)} trials, {cores} cores, {device}")
    cols, wall, compile_s, steps = run_hgjax(exp, rows, device)
    pieces = decompose.pieces(build_scene(exp.objects[0]).mesh, exp.coacd())
    mj_model = physics_model(pieces)
    nstep = max(1, round(steps / len(rows)))
    c_wall = run_c(mj_model, rows, nstep, cores)
    out = [
        {"path": f"hgjax physics, {device.platform} ({device.device_kind}), one batch",
         "trials": len(rows), "trials_per_s": len(rows) / wall, "steps_per_s": steps / wall,
         "compile_s": compile_s},
        {"path": f"MuJoCo C mujoco.rollout, {cores} threads, open-loop setpoints",
         "trials": len(rows), "trials_per_s": len(rows) / c_wall,
         "steps_per_s": len(rows) * nstep / c_wall, "compile_s": None},
    ]  # fmt: skip
    done = cols["success"].mean()
    print(f"pieces: {len(pieces)}; mean steps per trial: {nstep}; done: {done:.0%}")
    print("| path | trials | trials/s | steps/s | compile (s) | × C |")
    print("|---|---|---|---|---|---|")
    for r in out:
        ratio = r["steps_per_s"] / out[1]["steps_per_s"]
        compiled = "–" if r["compile_s"] is None else f"{r['compile_s']:.1f}"
        print(
            f"| {r['path']} | {r['trials']} | {r['trials_per_s']:,.2f} | "
            f"{r['steps_per_s']:,.0f} | {compiled} | {ratio:.2f} |"
        )
    return out
