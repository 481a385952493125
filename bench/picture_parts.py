"""Where a typical trial's picture spends its time, part by part, in this process: the
hand's pose solved again (`render.grasp_pose`), MuJoCo's render of its two views
(`render.render_grasp`), the figure built (`show.trial_figure`) and drawn and written
(`figures.save`), summed over a run's typical trials (`pictures.picks`, replayed first),
best of `--repeat` passes after one to warm up.

Usage: python bench/picture_parts.py RUN_DIR [--repeat 3]

Runs the tree it is imported from: for another revision, `git archive REV | tar -x -C T`
and `PYTHONPATH=T python bench/picture_parts.py RUN_DIR`.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("run", type=Path, help="a finished run directory (it is only read)")
    p.add_argument("--repeat", type=int, default=3)
    args = p.parse_args()
    from hgjax.render import choose_gl

    choose_gl()  # before MuJoCo's import
    from hgjax import render, seeing
    from hgjax.analysis import pictures, show
    from hgjax.analysis import replay as records
    from hgjax.analysis.figures import save
    from scenes.scene import build_scene

    run = records.load_run(args.run)
    geometric = [e.id for e in run.sweep.experiments if e.sensing == "geometric"]
    chosen = pictures.picks(run.trials[run.trials["experiment"].isin(geometric)])
    replays = seeing.replay(run, [c["trial_id"] for c in chosen])
    parts = ("pose", "render", "figure", "draw and save")
    best = dict.fromkeys(parts, float("inf"))
    with tempfile.TemporaryDirectory(prefix="picture_parts-") as tmp:
        for warm_up in [True] + [False] * args.repeat:
            took = dict.fromkeys(parts, 0.0)
            for r in replays:
                scene = build_scene(r.row["object_spec"], float(r.row["scale"]))
                t0 = time.perf_counter()
                q = render.grasp_pose(scene, r.x)
                t1 = time.perf_counter()
                quat = r.row[["quat_w", "quat_x", "quat_y", "quat_z"]].to_numpy(float)
                pos = r.row[["pos_x", "pos_y", "pos_z"]].to_numpy(float)
                views, note = render.render_grasp(scene, quat, pos, q, r.x[-1], r.n[-1])
                t2 = time.perf_counter()
                fig = show.trial_figure(r, scene.mesh, views, note)
                t3 = time.perf_counter()
                save(fig, Path(tmp) / "picture.png")
                t4 = time.perf_counter()
                for name, dt in zip(parts, (t1 - t0, t2 - t1, t3 - t2, t4 - t3), strict=True):
                    took[name] += dt
            if not warm_up:
                best = {name: min(best[name], took[name]) for name in parts}
    print(f"{len(replays)} typical trials of {args.run}, best of {args.repeat} "
          f"(load {os.getloadavg()[0]:.2f}); views: {note or 'rendered'}")  # fmt: skip
    for name in parts:
        print(f"  {name:<14} {best[name]:6.2f} s  ({best[name] / len(replays) * 1e3:5.0f} ms each)")
    print(f"  {'all':<14} {sum(best.values()):6.2f} s")


if __name__ == "__main__":
    main()
