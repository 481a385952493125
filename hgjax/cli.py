"""The `hgjax` command: scene, run, report, show, cache, bench.

Bad input of any kind ends in one line on stderr (`hgjax: ...`) and exit code 2.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import sys
import time
from pathlib import Path

from hgjax import profile  # first: its clock starts at import, about the process's start
from hgjax.errors import UserError
from hgjax.host import cores

PREALLOCATE = "XLA_PYTHON_CLIENT_PREALLOCATE"


def _gpu_memory_on_demand() -> None:
    """A GPU's memory taken as the program needs it, unless the user chose (`PREALLOCATE`):
    JAX's default takes 75% of the card at the first transfer, which on an H200 held up
    the study's cold start by 1.9 s (its "model" part, 2.0 s against 0.1; the study
    needs a few hundred MiB: the bench's GPU rows on its 14,800 trials peaked at 51–336
    MiB; PERFORMANCE.md v23)."""
    os.environ.setdefault(PREALLOCATE, "false")


def _quiet_imports() -> None:
    # MJX logs a line per optional backend it cannot import (warp); users need none of them.
    logging.getLogger().setLevel(logging.ERROR)
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, like every other refusal
        raise UserError(f"{self.prog}: {message}")


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not value > 0 or value != value or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return value


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {text}")
    return value


def cmd_scene(args) -> int:
    from scenes.objects import summary
    from scenes.scene import build_scene

    if args.section is not None:  # refuse a bad path before the build, not after it
        from hgjax.analysis.section import check_png_path, write_section

        check_png_path(args.section)
    scene = build_scene(args.object, args.scale)
    info = summary(scene.mesh)
    if args.json:
        print(json.dumps(info))
    else:
        _print_summary(scene, info)
    if args.section is not None:
        wrote = write_section(args.object, args.section, args.scale)
        # With --json, stdout stays one JSON object.
        print(f"wrote {wrote}", file=sys.stderr if args.json else sys.stdout)
    return 0


def _print_summary(scene, info: dict) -> None:
    lo, hi = info["bbox_min"], info["bbox_max"]
    size = " x ".join(f"{(b - a) * 1000:.1f}" for a, b in zip(lo, hi, strict=True))
    print(f"object      {scene.label} (scale {scene.scale:g})")
    print(f"triangles   {info['triangles']}")
    print(f"watertight  {info['watertight']}  bodies {info['bodies']}")
    print(f"volume      {info['volume'] * 1e6:.3f} cm^3")
    ratio = info["volume"] / info["hull_volume"]
    print(f"hull volume {info['hull_volume'] * 1e6:.3f} cm^3 (ratio {ratio:.3f})")
    print(f"bounding box {size} mm")
    print(f"model       {scene.model.nq} hand DoFs, {scene.model.nmesh} mesh, compiled in MuJoCo")


def cmd_run(args) -> int:
    if args.profile:
        profile.start()
    profile.add("import", profile.since_import())  # so far: what the parser imported
    started = None
    if args.out is not None and not (args.plan or args.distributed):
        with profile.part("import"):
            from hgjax.host import warm  # JAX alone
        # What an earlier run kept: the first chunk runs during the imports and the sweep.
        started = warm.start(Path(args.sweep), args.chunk_size, args.lanes, Path(args.out))
    with profile.part("import"):
        from hgjax.host.sweep import load_sweep, plan
    with profile.part("sweep"):
        sweep = load_sweep(args.sweep)
    if args.plan:
        p = plan(sweep)
        if args.json:
            print(json.dumps(p))
        else:
            for e in p["experiments"]:
                print(f"{e['experiment']:>14}  {e['trials']:>6} trials  {', '.join(e['objects'])}")
            print(f"{'total':>14}  {p['trials']:>6} trials")
        return 0
    if args.out is None:
        raise UserError("run: --out DIR is required (or --plan to print the plan)")
    if args.distributed:
        import jax

        jax.distributed.initialize(
            coordinator_address=args.coordinator,
            num_processes=args.num_processes,
            process_id=args.process_id,
        )
        process = (jax.process_index(), jax.process_count())
    else:
        process = (0, 1)
    reports = not args.no_report and process[0] == 0
    pictures = reports and not args.no_pictures
    # Before anything imports MuJoCo, which reads it once (the workers too): a run that
    # draws nothing needs no GL context, whose import is a tenth of a second.
    if pictures:
        from hgjax.render import choose_gl

        choose_gl()
    else:
        os.environ.setdefault("MUJOCO_GL", "disable")
    from hgjax.host.workers import picture_workers, report_workers

    replays = []  # the replays' programs, compiled beside the trials for the pictures
    t_start = time.perf_counter()
    # First: the workers' imports run beside ours, the compile and the trials.
    workers = picture_workers() if pictures else report_workers() if reports else None
    with workers or contextlib.nullcontext():
        with profile.part("import"):
            from hgjax.host.runner import run_sweep

        out = run_sweep(
            sweep,
            Path(args.out),
            chunk_size=args.chunk_size,
            lanes=args.lanes,
            progress=not args.no_progress,
            process=process,
            report=reports and not pictures,
            started=started,
            beside=_prepare_replays(sweep, replays) if pictures else None,
            workers=None if pictures else workers,
            compiling=None if workers is None else workers.import_here,
        )
        if pictures:  # the typical trials' pictures first: the report links them
            _pictures_and_report(out, sweep, workers, t_start, replays[0] if replays else None)
    if process[0] == 0:
        report = "" if args.no_report else f" and {out / 'report.md'}"
        print(f"wrote {out / 'trials.parquet'}{report}")
    if profile.enabled():  # on stderr, as `hgjax report --profile`: stdout says what was done
        print(profile.table(total=profile.since_import()), file=sys.stderr, flush=True)
    return 0


def _prepare_replays(sweep, into: list):
    """What `run_sweep` calls as its first trials start: `seeing.prepare`, its thread
    kept in `into`, where the trials run on an accelerator and leave the host's cores
    free. Not on the CPU: there the trials' devices are its cores, and a compile beside
    them slowed them by more than it saved the pictures (PERFORMANCE.md, v22)."""

    def beside(trials):
        import jax

        from hgjax.seeing import prepare

        if jax.devices()[0].platform != "cpu":
            into.append(prepare(sweep, trials))

    return beside


def _pictures_and_report(out: Path, sweep, workers, t_start: float, prepared=None) -> None:
    """The typical trials' pictures (`seeing.write_typical`, its replays' programs
    compiled in `prepared` where given), then the report, its figures drawn in `workers`
    too where given; timed. Pictures that cannot be drawn (one line says why) leave the
    report without them."""
    from hgjax.analysis.report import write_report
    from hgjax.seeing import write_typical

    t_pictures = time.perf_counter()
    try:
        with profile.part("pictures"):
            drawn = write_typical(out, workers, sweep, prepared)
    except UserError as err:
        print(f"pictures: none drawn ({err})", file=sys.stderr)
        drawn = []
    t_report = time.perf_counter()
    with profile.part("report"):
        write_report(out, workers)
    t_end = time.perf_counter()
    info = json.loads((out / "run.json").read_text())
    compiled = "" if info.get("compile_s") is None else f"compile {info['compile_s']:.1f} s, "
    print(
        f"{info['trials']} trials in {t_end - t_start:.1f} s ({compiled}"
        f"{len(drawn)} pictures {t_report - t_pictures:.1f} s, report {t_end - t_report:.1f} s)",
        flush=True,
    )


def cmd_show(args) -> int:
    from hgjax.render import choose_gl

    if not args.no_render:
        choose_gl()  # before anything imports MuJoCo
    from hgjax.seeing import show

    said, warned = show(args.dir, args.trial, args.out, args.animate, not args.no_render)
    for line in warned:
        print(line, file=sys.stderr)
    print("\n".join(said))
    return 0


def cmd_report(args) -> int:
    if args.profile:
        profile.start()
    with profile.part("report"):
        with profile.part("report/import"):
            from hgjax.analysis.report import write_report

        print(f"wrote {write_report(Path(args.dir))}")
    if profile.enabled():
        print(profile.table(total=profile.since_import()), file=sys.stderr)
    return 0


def cmd_cache(args) -> int:
    from hgjax.files import cache_dir, cached_files, clear_cache

    if args.action == "clear":
        n, size = clear_cache()
        print(f"removed {n} files ({size / 1e6:.1f} MB) from {cache_dir()}")
        return 0
    print(f"cache  {cache_dir()}  (HGJAX_CACHE; clear: hgjax cache clear)")
    for kind, files in cached_files().items():
        size = sum(p.stat().st_size for p in files)
        print(f"  {kind:<16} {len(files):>5} files  {size / 1e6:8.1f} MB")
    return 0


def cmd_bench(args) -> int:
    from hgjax.bench import main as bench_main

    return bench_main(args)


def parser() -> argparse.ArgumentParser:
    from hgjax.names import OBJECTS

    p = _Parser(prog="hgjax", description="Batched haptic grasp search in MuJoCo-MJX.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    s = sub.add_parser("scene", help="build a scene and summarise its object")
    s.add_argument("object", help=" | ".join(OBJECTS) + " | a mesh file")
    s.add_argument("--scale", type=_positive, default=1.0, help="size factor (default 1)")
    s.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    s.add_argument(
        "--section",
        metavar="FILE.png",
        help="also draw the object's cross-sections through the rotation axis into this PNG",
    )
    s.set_defaults(func=cmd_scene)

    r = sub.add_parser("run", help="run a sweep into a run directory")
    r.add_argument("sweep", help="the sweep file (TOML), e.g. sweeps/quick.toml")
    r.add_argument("--out", help="run directory (created; a rerun continues it)")
    r.add_argument("--plan", action="store_true", help="print the experiments and trial counts")
    r.add_argument("--json", action="store_true", help="with --plan: as JSON")
    r.add_argument("--chunk-size", type=_positive_int, help="trials per batch")
    r.add_argument(
        "--lanes",
        type=_positive_int,
        help="trials stepped at once; a lane whose trial ends takes the chunk's next "
        "(default: a lane per 4 trials, 16-32 per CPU core and 512-4096 per GPU, "
        "or per 2 trials up to 8192 on a GPU casting through clusters; "
        "a chunk with too few trials for that steps whole)",
    )
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.add_argument(
        "--profile",
        action="store_true",
        help="print where the run's time went, on stderr: import, mesh build, trace, lower, "
        "XLA compile, trials, pictures, report, and how much of each came before the first "
        "trial (also HGJAX_PROFILE=1)",
    )
    r.add_argument(
        "--no-report",
        action="store_true",
        help="write the trial table only (build the report later: hgjax report DIR)",
    )
    r.add_argument(
        "--no-pictures",
        action="store_true",
        help="no pictures of each experiment's typical trials (RUN_DIR/trials/) for the report",
    )
    r.add_argument(
        "--distributed",
        action="store_true",
        help="multi-host: jax.distributed.initialize, each process runs a share",
    )
    r.add_argument("--coordinator", help="with --distributed: host:port of process 0")
    r.add_argument("--num-processes", type=_positive_int)
    r.add_argument("--process-id", type=int)
    r.set_defaults(func=cmd_run)

    rep = sub.add_parser("report", help="rebuild summary, statistics, figures and report.md")
    rep.add_argument("dir", help="a run directory holding trials.parquet")
    rep.add_argument(
        "--profile", action="store_true", help="print where the time went, by part, on stderr"
    )
    rep.set_defaults(func=cmd_report)

    sh = sub.add_parser("show", help="draw one trial of a run: its contacts, residuals, the hand")
    sh.add_argument("dir", help="a run directory holding trials.parquet and sweep.toml")
    sh.add_argument(
        "--trial",
        required=True,
        help="a trial id (its trial_id in trials.parquet), or the first trial meeting a "
        "filter of column=value terms, e.g. experiment=concave_cube,success=false "
        "(also != < > <= >=)",
    )
    sh.add_argument("--out", required=True, metavar="FILE.png", help="the figure to write")
    sh.add_argument("--animate", metavar="FILE.gif", help="also the search as an animation")
    sh.add_argument("--no-render", action="store_true", help="no MuJoCo view of the hand (faster)")
    sh.set_defaults(func=cmd_show)

    c = sub.add_parser("cache", help="where built meshes and compiled programs are kept")
    c.add_argument(
        "action", nargs="?", choices=["clear"], help="clear: remove them (rebuilt when needed)"
    )
    c.set_defaults(func=cmd_cache)

    b = sub.add_parser("bench", help="hgjax against the serial and all-cores CPU references")
    b.add_argument("--quick", action="store_true", help="a CPU-sized subset (a couple of minutes)")
    b.add_argument(
        "--trials",
        type=_positive_int,
        help="this many of the bench's trials, evenly spread (default all: 2,800, or 14,800 "
        "with --study; 64 with --quick)",
    )
    b.add_argument(
        "--study",
        action="store_true",
        help="every trial of the study (sweeps/paper.toml, six experiments) in place of its "
        "concave-cube experiment",
    )
    b.add_argument(
        "--scaling", action="store_true", help="also trials/s against batch size and triangles"
    )
    b.add_argument("--json", help="also write the results to this JSON file")
    b.add_argument(
        "--physics",
        action="store_true",
        help="instead: physics-sensing trials in hgjax against MuJoCo C's multithreaded "
        "rollout of the same model (--trials of them; default 8 with --quick, else 256)",
    )
    b.set_defaults(func=cmd_bench)
    return p


def main(argv=None) -> int:
    _quiet_imports()
    cores.every_core()  # before anything starts JAX's backend
    _gpu_memory_on_demand()
    try:
        args = parser().parse_args(argv)
        return args.func(args)
    except UserError as e:
        print(f"hgjax: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(
            "hgjax: interrupted; finished chunks are kept, rerun the same command to continue",
            file=sys.stderr,
        )
        return 130


def entry() -> None:
    """The `hgjax` command: `main`, then out at once. Every file is written and closed
    by then; what the interpreter would do next (tear down JAX's backends and every
    module: 0.56 s of the quick sweep's 0.92 s from the end of `hgjax run` to its exit
    on the 2-core CPU, PERFORMANCE.md v26) writes nothing, so the process skips it."""
    code = main()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(OSError):  # a reader gone (`hgjax ... | head`)
            stream.flush()
    os._exit(code)


if __name__ == "__main__":
    entry()
