"""Command line: parses arguments, calls the Python API, prints, sets exit codes.

Exit status: 0 success, 2 bad input or refused output (one clear message), 1 a bug.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from ._version import __version__
from .errors import InputError, KinesyncError

console = Console(stderr=True, highlight=False)
out_console = Console(highlight=False)


def _progress() -> Progress:
    return Progress(TextColumn("[bold]{task.description}"), BarColumn(),
                    TextColumn("{task.completed}/{task.total}"), TimeElapsedColumn(),
                    console=console, transient=True, disable=not console.is_terminal)


def timing_table(report: dict) -> Table:
    """The paper's Table 2: per segment, each performer's original and new rate."""
    names = report["names"]
    t = Table(title="Keyframe timing (paper Table 2)", title_justify="left")
    t.add_column("segment", justify="right")
    t.add_column("duration s", justify="right")
    for n in names:
        t.add_column(f"{n} fps", justify="right")
        t.add_column(f"{n} ×", justify="right")
        t.add_column(f"{n} ✈", justify="center")
    for s in report["segments"]:
        row = [str(s["index"]) + (" tail" if s["kind"] == "tail" else ""),
               f"{s['duration_s']:.3f}"]
        for n in names:
            p = s["performers"][n]
            row += [f"{p['source_fps']:.4g}→{p['fps']:.4g}", f"{p['speed']:.3f}",
                    "✈" if p["airborne"] else ""]
        t.add_row(*row)
    return t


def error_table(report: dict) -> Table | None:
    """The paper's Table 3: relative-position error per segment, before and after (cm)."""
    m = report.get("metrics", {}).get("relative_error_cm")
    if not m:
        return None
    t = Table(title="Relative position error, cm (paper Table 3)", title_justify="left")
    for c in ("segment", "before", "after"):
        t.add_column(c, justify="right")
    for k, (b, a) in enumerate(zip(m["before"], m["after"], strict=True)):
        t.add_row(str(k + 1), "–" if b is None else f"{b:.1f}", "–" if a is None else f"{a:.1f}")
    t.add_row("sum", f"{m['before_sum']:.1f}", f"{m['after_sum']:.1f}", style="bold")
    t.add_row("mean", f"{m['before_mean']:.1f}", f"{m['after_mean']:.1f}", style="bold")
    return t


def print_summary(report: dict) -> None:
    """The paper's Table 2 and, with an evaluation, Table 3, on standard output; the fitted
    orientation, with a warning where the keyframes determine it only loosely."""
    out_console.print(timing_table(report))
    et = error_table(report)
    if et is not None:
        out_console.print(et)
    for name, o in (report.get("orientation") or {}).items():
        line = f"orientation of {name}: turned {o['yaw_deg']:+.1f}° to fit the relations"
        if not o.get("well_determined", True):
            line += (f" (loosely determined: its keyframes lie within {o['spread_m']:.2f} m; "
                     "set [placement] orient = false if the take was not turned)")
        out_console.print(escape(line))


def cmd_edit(args: argparse.Namespace) -> int:
    from .compose import compose
    from .output import check_out_path, check_output, write_result
    from .scene import load_scene
    from .summary import report_dict

    t0 = time.perf_counter()
    check_out_path(args.out, args.force)  # before any work: it can fail only at the end
    scene = load_scene(args.scene, preset=args.preset)
    with console.status("composing") as status:
        result = compose(scene, progress=lambda msg: status.update(msg))
    check_output(Path(args.out), result, args.force)
    with _progress() as bar:
        task = bar.add_task("writing", total=1)

        def tick(what: str, i: int, n: int) -> None:
            bar.update(task, description=what, completed=i, total=n)

        write_result(result, args.out, force=args.force, progress=tick,
                     report=not args.no_report, jobs=args.jobs,
                     materialize=args.materialize)
    rep = report_dict(result)
    print_summary(rep)
    out_console.print(f"l (eq. 4) = [{', '.join(f'{x:.3f}' for x in rep['l'])}] m   "
                      f"preset = {scene.preset}   wrote {args.out}/ in "
                      f"{time.perf_counter() - t0:.1f} s")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    """Recompute the metrics and the report of an existing result folder."""
    from .compose import compose
    from .output import write_report_files
    from .scene import load_scene

    scene = load_scene(args.scene, preset=args.preset)
    with console.status("evaluating") as status:
        result = compose(scene, progress=lambda msg: status.update(msg))
    rep = write_report_files(result, args.out, report=not args.no_report)
    print_summary(rep)
    out_console.print(f"updated report.json{'' if args.no_report else ' and report.html'} "
                      f"in {args.out}/")
    return 0


def cmd_synth(args: argparse.Namespace) -> int:
    """Turn a BVH take into a synthetic 3D video (per-frame meshes)."""
    from .demo import synth_video
    from .units import metres_per_unit

    try:
        mpu = metres_per_unit(args.units)
    except ValueError as e:
        raise InputError(str(e), where="--units") from None
    paths = synth_video(args.bvh, mpu, args.out, fmt=args.format, seed=args.seed,
                        voxel=args.voxel)
    console.print(f"wrote {len(paths)} {args.format.upper()} frames to {args.out}/")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from .demo import make_demo

    out = Path(args.out)
    scene = make_demo(out / "input", seed=args.seed)
    console.print(f"demo inputs written to {scene.parent}/ (scene: {scene})")
    ns = argparse.Namespace(scene=scene, out=out / "result", preset=args.preset, force=True,
                            no_report=False, jobs=None, materialize=False)
    return cmd_edit(ns)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="kinesync",
        description="Compose separately captured performers (BVH skeletons, 3D video mesh "
                    "sequences) into one scene: only root trajectories and playback speed "
                    "are edited, so the captured meshes are never deformed.")
    p.add_argument("--version", action="version", version=f"kinesync {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    e = sub.add_parser("edit", help="compose a scene file into a result folder",
                       description="Run the method on SCENE (TOML, see the README) and write "
                                   "report.json, edited BVH, root and timeline CSVs, the "
                                   "report and edited mesh frames into --out.")
    e.add_argument("scene", type=Path, help="scene file (TOML)")
    e.add_argument("--out", "-o", type=Path, required=True, help="result folder to write")
    e.add_argument("--preset", choices=["default", "paper"], default=None,
                   help="'paper' reproduces the paper exactly (integer fps rates as its "
                        "Table 2; no orientation fit, contact hold or rate ramp); 'default' "
                        "adds them (see the README); default: the scene's [scene] preset, "
                        "else 'default'")
    e.add_argument("--force", action="store_true", help="replace an existing --out folder")
    e.add_argument("--no-report", action="store_true", help="skip report.html and plots")
    e.add_argument("--jobs", "-j", type=int, default=None,
                   help="worker processes for mesh rewriting (default: all cores)")
    e.add_argument("--materialize", action="store_true",
                   help="also write a constant-rate mesh sequence at the output fps")
    e.set_defaults(func=cmd_edit)

    v = sub.add_parser("evaluate", help="recompute metrics and report of an existing result",
                       description="Recompute report.json's metrics and report.html/PNGs for "
                                   "an existing result folder (the edited files are left as "
                                   "they are).")
    v.add_argument("scene", type=Path, help="the scene file the result was made from")
    v.add_argument("--out", "-o", type=Path, required=True, help="existing result folder")
    v.add_argument("--preset", choices=["default", "paper"], default=None)
    v.add_argument("--no-report", action="store_true", help="only report.json")
    v.set_defaults(func=cmd_evaluate)

    d = sub.add_parser("demo", help="generate the built-in demo scene and compose it",
                       description="Write a small generated two-performer scene into "
                                   "OUT/input and its composition into OUT/result.")
    d.add_argument("--out", "-o", type=Path, default=Path("demo"), help="demo folder")
    d.add_argument("--seed", type=int, default=7, help="seed of the demo's random shift")
    d.add_argument("--preset", choices=["default", "paper"], default=None)
    d.set_defaults(func=cmd_demo)

    y = sub.add_parser("synth", help="make a synthetic 3D video (mesh per frame) from a BVH",
                       description="Turn a BVH take into a per-frame mesh sequence like a "
                                   "real capture: a capsule body around the bones, re-meshed "
                                   "by marching cubes every frame (topology differs per "
                                   "frame), per-vertex colour, in the BVH's units.")
    y.add_argument("bvh", type=Path, help="input BVH")
    y.add_argument("--out", "-o", type=Path, required=True, help="folder for frame_NNNNN.*")
    y.add_argument("--units", default="m", help="length unit of the BVH (default m)")
    y.add_argument("--format", choices=["ply", "obj"], default="ply")
    y.add_argument("--voxel", type=float, default=0.025, help="voxel size, metres")
    y.add_argument("--seed", type=int, default=0, help="seed of the per-frame grid jitter")
    y.set_defaults(func=cmd_synth)

    from .benchmark import add_make_benchmark_command
    from .suggest import add_suggest_command
    from .viewer import add_view_command

    add_view_command(sub)
    add_make_benchmark_command(sub)
    add_suggest_command(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args))
    except KinesyncError as e:
        console.print(f"[bold red]error:[/] {escape(str(e))}", markup=True, soft_wrap=True)
        return 2
    except KeyboardInterrupt:
        console.print("interrupted")
        return 130
    except OSError as e:  # the system refused (disk full, permissions, ...): not a bug
        where = f"{e.filename}: " if e.filename else ""
        console.print(f"[bold red]error:[/] {escape(where + (e.strerror or str(e)))}",
                      markup=True, soft_wrap=True)
        return 2


if __name__ == "__main__":
    sys.exit(main())
