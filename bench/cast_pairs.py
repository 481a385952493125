"""The study's own rays: how many cluster boxes they enter, and each cast timed on them.

Records every clustered cast of a `rollout.batch` of the study's first `--lanes`
concave-cube trials (a debug callback in the cast's batching rule: each call's rays,
lanes × rays a lane), prints how many boxes the rays enter, then replays the recorded
6-ray casts through this tree's cast, the brute force and, with `--against REV`, that
revision's `hgjax/trial/geometry.py` (which imports nothing of hgjax; e.g. b3cc5f9, the
cast as (ray, box) pairs, PERFORMANCE.md v15), each jitted once
and vmapped over the lanes as in the rollout: CPU ms a call, and how many calls' hits
differ from the brute force's (hit, face; distances beyond 64 ulps).

Usage: python bench/cast_pairs.py [--lanes 32] [--calls 40] [--against REV]
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import trial_parts  # noqa: E402

from hgjax.trial import geometry, rollout  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def record(lanes: int):
    """The model and every clustered cast's (obj, origin, direction, length), as NumPy."""
    calls = []
    rule, target = geometry._cast_batched, geometry.cast_clustered

    def keep(*a):
        calls.append(tuple(np.asarray(x) for x in a))

    def recording(size, batched, objects, obj, origin, direction, length):
        full = lambda a, b: a if b else jnp.broadcast_to(a, (size,) + a.shape)  # noqa: E731
        args = [
            full(a, b) for a, b in zip((obj, origin, direction, length), batched[1:], strict=True)
        ]
        jax.debug.callback(keep, *args)
        return rule(size, batched, objects, obj, origin, direction, length)

    target.def_vmap(recording)
    try:
        model, params, inputs = trial_parts.batch(lanes)
        jax.block_until_ready(jax.jit(rollout.batch)(model, params, inputs))
    finally:
        target.def_vmap(rule)
    return model, calls


def lane_obj(call) -> np.ndarray:
    """Each lane's object of a recorded call (a cast's rule sees one index a lane, or
    one a ray)."""
    obj = call[0]
    return obj if obj.ndim == 1 else obj[:, 0]


def entered(objects, obj, origin, direction, length) -> np.ndarray:
    """Boxes each ray enters (NumPy, float64)."""
    lo, hi = np.asarray(objects.lo)[obj], np.asarray(objects.hi)[obj]
    inv = 1 / np.where(np.abs(direction) > 1e-38, direction, 1e-38)
    t1, t2 = (lo - origin[:, None]) * inv[:, None], (hi - origin[:, None]) * inv[:, None]
    near = np.maximum(np.minimum(t1, t2).max(-1), 0)
    far = np.maximum(t1, t2).min(-1)
    return (np.all(lo <= hi, -1) & (near <= far) & (near <= length[:, None])).sum(1)


def module_of(rev: str, into: Path):
    """`hgjax/trial/geometry.py` of revision `rev`, imported as a module of its own."""
    text = subprocess.run(
        ["git", "-C", str(ROOT), "show", f"{rev}:hgjax/trial/geometry.py"],
        capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    path = into / f"geometry_{rev}.py"
    path.write_text(text)
    spec = importlib.util.spec_from_file_location(f"geometry_{rev}", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lanes", type=int, default=32)
    ap.add_argument("--calls", type=int, default=40)
    ap.add_argument("--against", metavar="REV")
    args = ap.parse_args()
    model, calls = record(args.lanes)
    objects = model.objects
    print(f"{len(calls)} casts recorded, {objects.lo.shape[1]} boxes a mesh")
    for per in sorted({c[1].shape[1] for c in calls}):
        some = [c for c in calls if c[1].shape[1] == per]
        flat = [
            np.concatenate([c[k].reshape((-1,) + c[k].shape[2:]) for c in some]) for k in (1, 2, 3)
        ]
        obj = np.concatenate([np.repeat(lane_obj(c), per) for c in some])
        n = entered(objects, obj, *flat)
        by_ray = n.reshape(-1, per).mean(0)
        print(
            f"{per}-ray casts: {len(n)} rays, boxes entered: mean {n.mean():.2f}, none "
            f"{np.mean(n == 0):.0%}, max {n.max()}; by ray of a cast: "
            + " ".join(f"{b:.2f}" for b in by_ray)
        )
    six = [c for c in calls if c[1].shape[1] == 6][:: max(1, len(calls) // args.calls)]
    # A lane's rays share its object: one index a lane, as the rollout passes it.
    six = [(jnp.asarray(lane_obj(c)),) + tuple(jnp.asarray(a) for a in c[1:]) for c in six]
    six = six[: args.calls]
    casts = {"this tree": geometry.cast_in}
    with tempfile.TemporaryDirectory() as tmp:
        if args.against:
            casts[args.against] = module_of(args.against, Path(tmp)).cast_in
        brute = jax.jit(jax.vmap(lambda i, o, d, n: geometry._cast_brute(objects, i, o, d, n)))
        fns = {
            k: jax.jit(jax.vmap(lambda i, o, d, n, f=f: f(objects, i, o, d, n)))
            for k, f in casts.items()
        }
        fns["brute force"] = brute
        want = [brute(*c) for c in six]
        for name, fn in fns.items():
            bad = 0
            for c, w in zip(six, want, strict=True):
                got = fn(*c)
                same = all(np.array_equal(getattr(got, f), getattr(w, f)) for f in ("hit", "face"))
                eps = 64 * np.finfo(np.float32).eps
                close = np.allclose(got.dist, w.dist, rtol=eps, atol=0)
                bad += not (same and close)
            best = []
            for _ in range(3):
                c0 = time.process_time()
                for c in six:
                    jax.block_until_ready(fn(*c))
                best.append((time.process_time() - c0) / len(six) * 1e3)
            print(
                f"{name:<12} {min(best):6.2f} CPU ms a cast (best of 3 passes), "
                f"{bad} of {len(six)} casts differ"
            )
        print(f"every recorded cast, this tree against the brute force: {diff(calls, fns)}")
    return 0


def diff(calls, fns) -> str:
    """The rays of every recorded 6-ray cast whose hit or face differ between this tree's
    cast and the brute force, with both distances."""
    rays, out = 0, []
    for c in calls:
        if c[1].shape[1] != 6:
            continue
        args = (jnp.asarray(lane_obj(c)),) + tuple(jnp.asarray(a) for a in c[1:])
        got, want = fns["this tree"](*args), fns["brute force"](*args)
        rays += got.hit.size
        odd = (np.asarray(got.hit) != np.asarray(want.hit)) | (
            np.asarray(got.face) != np.asarray(want.face)
        )
        for lane, r in np.argwhere(odd):
            out.append(
                f"(hit {bool(got.hit[lane, r])} at {float(got.dist[lane, r]):.3g} m against "
                f"{bool(want.hit[lane, r])} at {float(want.dist[lane, r]):.3g} m, ray {r})"
            )
    return f"{len(out)} of {rays} rays differ " + " ".join(out)


if __name__ == "__main__":
    sys.exit(main())
