"""How far a CoACD convex decomposition is from the true mesh, where a fingertip touches.

Physics sensing (MJX dynamics) must collide the object as convex pieces: MJX collides a
mesh as its convex hull. This measures, per object and per CoACD concavity threshold:
the pieces, the time to decompose, the surface error (distance from the true surface to
the union of the pieces, sampled), and the contact-normal error of a touch: rays aimed
at true surface points along their true inward normal, from 5 mm outside, against the
union of the pieces (the first hit), the angle between the piece's face normal and the
true one. Errors are reported over all samples and over the concave samples alone.

Usage: python bench/decomposition.py [OBJECT ...]  (default: concave_cube capped_cylinder)

Measured on the 2-core CPU (CoACD 1.0.14, 3,000 samples; "concave" = the samples whose
discrete mean curvature at 3 mm is negative):

| object | threshold | pieces | time (s) | surface error (mm) | normal error (°): all; concave |
|---|---|---|---|---|---|
| concave_cube | 0.2 | 12 | 7.5 | 2.87 / 4.99 | 21.5 / 47.7; 25.4 / 126.9 |
| concave_cube | 0.1 | 54 | 23.9 | 0.85 / 2.22 | 9.3 / 20.7; 10.6 / 18.7 |
| concave_cube | 0.05 | 105 | 33.9 | 0.45 / 1.10 | 6.4 / 13.2; 7.5 / 13.4 |
| concave_cube | 0.03 | 179 | 66.1 | 0.27 / 0.62 | 5.0 / 10.0; 6.1 / 10.1 |
| capped_cylinder | 0.2 | 1 | 0.3 | 2.08 / 4.10 | 7.8 / 27.2; 58.7 / 175.7 |
| capped_cylinder | 0.1 | 5 | 28.3 | 0.52 / 1.95 | 2.6 / 14.4; 10.6 / 24.2 |
| capped_cylinder | 0.05 | 12 | 52.5 | 0.41 / 0.97 | 1.9 / 8.7; 6.3 / 11.7 |
| capped_cylinder | 0.03 | 16 | 76.7 | 0.38 / 0.80 | 1.6 / 7.0; 5.2 / 8.4 |

Errors are mean / 95th percentile. The done test's |f_n| < 0.1 allows about 6° of
misalignment; only the finest pieces bring the concave regions' normal error near that,
and a ray against a piece is the worst case (a rounded fingertip touching an edge
between pieces gets a blend of their normals).
"""

import sys
import time

import coacd
import numpy as np
import trimesh

from scenes.objects import load_object

THRESHOLDS = (0.2, 0.1, 0.05, 0.03)
SAMPLES = 3000
PREPROCESS = {"capped_cylinder": "on"}
"""CoACD's manifold preprocessing per object (default "auto": check the mesh, remesh only
if needed). "on" always remeshes first: CoACD 1.0.14 aborts ("unexpected code path") on
the capped cylinder's zero-area slivers otherwise."""


def decompose(mesh, threshold, preprocess="auto"):
    parts = coacd.run_coacd(
        coacd.Mesh(mesh.vertices, mesh.faces),
        threshold=threshold,
        max_convex_hull=-1,
        seed=0,
        preprocess_mode=preprocess,
    )
    return [trimesh.Trimesh(v, f) for v, f in parts]


def concave_samples(mesh, points, faces):
    """A sample is concave where its face is on a cavity: the mean curvature sign from
    trimesh's discrete measure at a 3 mm radius is negative."""
    curv = trimesh.curvature.discrete_mean_curvature_measure(mesh, points, 0.003)
    return curv < -1e-7


def main(names):
    coacd.set_log_level("error")
    head = ["object", "threshold", "pieces", "time (s)", "surface error mean / p95 (mm)",
            "normal error mean / p95 (°): all; concave", "concave samples"]  # fmt: skip
    print("| " + " | ".join(head) + " |")
    print("|---|---|---|---|---|---|---|")
    for name in names:
        mesh = load_object(name)
        points, faces = trimesh.sample.sample_surface(mesh, SAMPLES, seed=0)
        normals = mesh.face_normals[faces]
        concave = concave_samples(mesh, points, faces)
        for th in THRESHOLDS:
            t0 = time.perf_counter()
            parts = decompose(mesh, th, PREPROCESS.get(name, "auto"))
            dt = time.perf_counter() - t0
            union = trimesh.util.concatenate(parts)
            origins = points + 0.005 * normals
            loc, ray, tri = union.ray.intersects_location(origins, -normals, multiple_hits=True)
            # First hit per ray: the nearest location along it.
            dist = np.full(len(points), np.inf)
            face = np.full(len(points), -1)
            d = np.einsum("ij,ij->i", loc - origins[ray], -normals[ray])
            order = np.lexsort((d, ray))
            first = np.r_[True, ray[order][1:] != ray[order][:-1]]
            r, k = ray[order][first], order[first]
            dist[r], face[r] = d[k], tri[k]
            hit = face >= 0
            surf_err = np.abs(dist[hit] - 0.005) * 1000
            cos = np.einsum("ij,ij->i", union.face_normals[face[hit]], normals[hit])
            ang = np.degrees(np.arccos(np.clip(cos, -1, 1)))
            cc = concave[hit]

            def pct(a):
                return f"{a.mean():.2f} / {np.percentile(a, 95):.2f}"

            print(
                f"| {name} | {th} | {len(parts)} | {dt:.1f} | {pct(surf_err)} | "
                f"{pct(ang)}; {pct(ang[cc])} | {cc.mean():.0%} |",
                flush=True,
            )


if __name__ == "__main__":
    main(sys.argv[1:] or ["concave_cube", "capped_cylinder"])
