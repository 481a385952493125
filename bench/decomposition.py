# ruff: noqa: E501  (the measured table in the docstring is wider than a line)
"""How far a CoACD convex decomposition is from the true mesh where a fingertip touches,
and what its pieces cost each MJX step: the measurement behind `scenes.decompose.Coacd`.

Physics sensing (MJX dynamics) must collide the object as convex pieces: MJX collides a
mesh as its convex hull. This measures, per object and per CoACD concavity threshold
(the other parameters `Coacd`'s defaults; pieces through `scenes.decompose.pieces`, so
its disk cache and shipped files serve a rerun):

* the pieces, and the time to decompose ("cached" when they came from the cache);
* the surface error: rays aimed at true surface points along their true inward normal,
  from 5 mm outside, against the union of the pieces; the distance from the first hit to
  the true point;
* the ray's normal error: the angle between the hit piece's face normal and the true one
  (a sharp probe's worst case);
* the rounded fingertip's normal error: a sphere of the tip's radius (6.5 mm) moved along
  the true inward normal onto the union of the pieces (MuJoCo C's collision distances,
  iterated) until it overlaps by `PRESS`, then the penetration-weighted mean of MuJoCo's
  contact normals, which is the direction of a frictionless tip's net contact force
  under a linear contact spring; against the true normal;
* the cost per step: MJX steps of that sphere, on three slide joints and falling onto the
  object under gravity, its collisions against every piece (`max_contact_points` 8, as
  in physics sensing), `BATCH` of them vmapped, `STEPS` steps in a scan, timed after the
  compile; and MuJoCo C's steps/s of one such tip on one thread.

Errors are over all samples and over the concave samples alone (mean / 95th percentile).
Usage: python bench/decomposition.py [OBJECT ...]  (default: sphere cube concave_cube
capped_cylinder); thresholds `THRESHOLDS`, convex objects one piece (their hull).

Measured on the 2-core CPU shared with other jobs (load 7-12: timings rough, about ±2×
between runs; CoACD 1.0.14, preprocess "on", 3,000 samples, 1,000 for the tip; "concave" =
the samples whose discrete mean curvature at 3 mm is negative; MJX at batch 64), printed
by `python bench/decomposition.py concave_cube capped_cylinder sphere cube`:

| object | threshold | pieces | CoACD (s) | surface error (mm) | ray normal error (°): all; concave | tip normal error (°): all; concave | MJX compile (s) | MJX steps/s | C steps/s | concave samples |
|---|---|---|---|---|---|---|---|---|---|---|
| concave_cube | 0.2 | 9 | 264 | 5.31 / 21.81 | 35.40 / 130.02; 45.46 / 149.96 | 14.08 / 31.49; 15.17 / 24.49 | 84 | 10,660 | 18,739 | 65% |
| concave_cube | 0.1 | 56 | cached | 1.11 / 2.46 | 9.71 / 23.14; 10.76 / 19.56 | 8.04 / 18.56; 9.54 / 18.62 | 199 | 12,054 | 34,577 | 65% |
| concave_cube | 0.05 | 110 | cached | 0.71 / 1.35 | 6.52 / 16.83; 7.11 / 12.45 | 4.44 / 10.23; 4.82 / 9.58 | 452 | 1,863 | 12,412 | 65% |
| capped_cylinder | 0.2 | 1 | 3 | 1.89 / 3.99 | 7.29 / 27.17; 53.03 / 172.85 | 3.26 / 24.31; 16.46 / 24.31 | 49 | 45,711 | 35,665 | 11% |
| capped_cylinder | 0.1 | 4 | cached | 0.55 / 2.36 | 2.91 / 20.29; 12.44 / 24.22 | 2.86 / 15.17; 10.16 / 17.14 | 59 | 56,660 | 62,565 | 11% |
| capped_cylinder | 0.05 | 12 | cached | 0.41 / 0.96 | 1.84 / 8.61; 6.27 / 10.93 | 2.27 / 7.48; 5.25 / 10.97 | 67 | 9,934 | 33,226 | 11% |
| sphere | hull | 1 | cached | 0.00 / 0.00 | 0.00 / 0.00; – | 0.00 / 0.00; – | 31 | 53,291 | 90,996 | 0% |
| cube | hull | 1 | cached | 0.00 / 0.00 | 0.00 / 0.00; – | 0.00 / 0.00; – | 23 | 74,706 | 135,548 | 0% |

The choice (`scenes.decompose.Coacd`, README "Physics sensing"): threshold 0.05, the
only one whose rounded-tip error on the concave cube is below the ~6° the done test
allows (|f_n| < 0.1); 0.03 was not run here (see `THRESHOLDS`).
"""

import sys
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import trimesh
from mujoco import mjx

from scenes import decompose
from scenes.objects import load_object

THRESHOLDS = (0.2, 0.1, 0.05)
"""0.03 (179 pieces of the concave cube, about 1.5° better ray normals than 0.05 in the
table this bench printed before, with CoACD's "auto" preprocessing) is left out: CoACD took over 11 minutes for 0.05 on
the shared 2-core CPU, and MJX compiles a collision function per piece."""
SAMPLES = 3000
TIP_SAMPLES = 1000
TIP_RADIUS = 0.0065
"""The fingertip's radius (scenes/hand.xml: the distal capsule's)."""
PRESS = 0.0005
"""How far the tip overlaps the pieces when its normal is read, m."""
BATCH, STEPS = 64, 20


def concave_samples(mesh, points):
    """A sample is concave where its face is on a cavity: the mean curvature sign from
    trimesh's discrete measure at a 3 mm radius is negative."""
    curv = trimesh.curvature.discrete_mean_curvature_measure(mesh, points, 0.003)
    return curv < -1e-7


def tip_model(parts, margin=0.0, max_contact_points=8) -> mujoco.MjModel:
    """A sphere of the tip's radius on three slide joints above the pieces (static mesh
    geoms of the world body), colliding with the pieces only."""
    spec = mujoco.MjSpec()
    spec.option.gravity = [0.0, 0.0, -9.81]
    spec.add_numeric(name="max_contact_points", data=[max_contact_points])
    top = max(p[:, 2].max() for p in parts)
    for i, v in enumerate(parts):
        spec.add_mesh(name=f"piece{i}", uservert=v.ravel().tolist())
        spec.worldbody.add_geom(
            type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"piece{i}", contype=0, conaffinity=1
        )
    tip = spec.worldbody.add_body(name="tip", pos=[0.0, 0.0, top + TIP_RADIUS + 0.001])
    for axis in np.eye(3):
        tip.add_joint(type=mujoco.mjtJoint.mjJNT_SLIDE, axis=axis.tolist(), damping=0.5)
    tip.add_geom(
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
        size=[TIP_RADIUS, 0, 0],
        mass=0.01,
        contype=1,
        conaffinity=0,
        condim=1,
        margin=margin,
    )
    return spec.compile()


def tip_normals(parts, points, normals):
    """The normal a rounded tip pressed on the pieces senses at each true surface point
    (NaN where it found no piece): see the module docstring."""
    m = tip_model(parts, margin=0.01)
    d = mujoco.MjData(m)
    base, tip = m.body_pos[1], m.ngeom - 1
    sensed = np.full_like(normals, np.nan)
    for k, (p, n) in enumerate(zip(points, normals, strict=True)):
        centre = p + (TIP_RADIUS + 0.004) * n
        for _ in range(6):
            d.qpos[:] = centre - base
            mujoco.mj_forward(m, d)
            if d.ncon == 0:
                break
            gap = d.contact.dist[: d.ncon].min()
            if abs(gap + PRESS) < 1e-5:
                break
            centre = centre - (gap + PRESS) * n
        if d.ncon == 0:
            continue
        c = d.contact[: d.ncon]
        # frame[0] points from geom1 to geom2: outward where the tip is geom2.
        w = np.maximum(-c.dist, 0.0) * np.where(c.geom[:, 1] == tip, 1.0, -1.0)
        f = (w[:, None] * c.frame[:, :3]).sum(axis=0)
        sensed[k] = f / max(np.linalg.norm(f), 1e-12)
    return sensed


def step_rate(parts) -> tuple[float, float]:
    """(compile s, MJX steps/s) of `BATCH` tips falling onto the pieces, `STEPS` steps."""
    m = tip_model(parts)
    mx = mjx.put_model(m)

    def run(qpos):
        d = mjx.make_data(mx).replace(qpos=qpos)
        d = jax.lax.scan(lambda d, _: (mjx.step(mx, d), None), d, None, length=STEPS)[0]
        return d.qpos

    qpos = jnp.asarray(np.random.default_rng(0).uniform(-0.01, 0.01, (BATCH, 3)), jnp.float32)
    qpos = qpos.at[:, 2].set(0.0)
    t0 = time.perf_counter()
    fn = jax.jit(jax.vmap(run)).lower(qpos).compile()
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(fn(qpos))
    t0 = time.perf_counter()
    jax.block_until_ready(fn(qpos))
    return compile_s, BATCH * STEPS / (time.perf_counter() - t0)


def c_step_rate(parts, steps=2000) -> float:
    """MuJoCo C's steps/s of one tip falling onto the pieces, on one thread (C culls the
    pairs in a broad phase; MJX tests every pair)."""
    m = tip_model(parts)
    d = mujoco.MjData(m)
    mujoco.mj_step(m, d, 200)
    t0 = time.perf_counter()
    mujoco.mj_step(m, d, steps)
    return steps / (time.perf_counter() - t0)


def first_hits(union, origins, directions):
    """Distance and face of the first hit of each ray on `union` (inf, -1: a miss)."""
    loc, ray, tri = union.ray.intersects_location(origins, directions, multiple_hits=True)
    dist = np.full(len(origins), np.inf)
    face = np.full(len(origins), -1)
    d = np.einsum("ij,ij->i", loc - origins[ray], directions[ray])
    order = np.lexsort((d, ray))
    first = np.r_[True, ray[order][1:] != ray[order][:-1]]
    r, k = ray[order][first], order[first]
    dist[r], face[r] = d[k], tri[k]
    return dist, face


def angles(a, b):
    return np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", a, b), -1, 1)))


def pct(a):
    a = a[np.isfinite(a)]
    return f"{a.mean():.2f} / {np.percentile(a, 95):.2f}" if len(a) else "–"


def main(names):
    head = ["object", "threshold", "pieces", "CoACD (s)", "surface error (mm)",
            "ray normal error (°): all; concave", "tip normal error (°): all; concave",
            "MJX compile (s)", "MJX steps/s", "C steps/s", "concave samples"]  # fmt: skip
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for name in names:
        mesh = load_object(name)
        points, faces = trimesh.sample.sample_surface(mesh, SAMPLES, seed=0)
        normals = mesh.face_normals[faces]
        concave = concave_samples(mesh, points)
        convex = mesh.is_convex
        for th in (None,) if convex else THRESHOLDS:
            params = decompose.Coacd() if convex else decompose.Coacd(threshold=th)
            t0 = time.perf_counter()
            parts = decompose.pieces(mesh, params)
            dt = time.perf_counter() - t0
            union = trimesh.util.concatenate([trimesh.convex.convex_hull(p) for p in parts])
            dist, face = first_hits(union, points + 0.005 * normals, -normals)
            hit = face >= 0
            surf = np.abs(dist[hit] - 0.005) * 1000
            ray = angles(union.face_normals[face[hit]], normals[hit])
            tip = angles(tip_normals(parts, points[:TIP_SAMPLES], normals[:TIP_SAMPLES]),
                         normals[:TIP_SAMPLES])  # fmt: skip
            compile_s, rate = step_rate(parts)
            cc, tc = concave[hit], concave[:TIP_SAMPLES]
            print(
                f"| {name} | {'hull' if convex else th} | {len(parts)} | "
                f"{'cached' if dt < 1 else f'{dt:.0f}'} | {pct(surf)} | "
                f"{pct(ray)}; {pct(ray[cc])} | {pct(tip)}; {pct(tip[tc])} | "
                f"{compile_s:.0f} | {rate:,.0f} | {c_step_rate(parts):,.0f} | "
                f"{concave.mean():.0%} |",
                flush=True,
            )


if __name__ == "__main__":
    main(sys.argv[1:] or ["sphere", "cube", "concave_cube", "capped_cylinder"])
