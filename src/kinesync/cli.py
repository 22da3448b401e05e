"""Command line: parses arguments, calls the Python API, prints, sets exit codes.

Exit status: 0 success, 2 bad input or refused output (one clear message), 1 a bug.
"""

from __future__ import annotations

import argparse
import functools
import json
import signal
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table
from rich.text import Text

from ._version import __version__
from .errors import InputError, KinesyncError
from .options import DIFFICULTIES, MESH_FORMATS, PRESETS, UP_AXES_NAMES

if TYPE_CHECKING:
    from .composition import Composition

console = Console(stderr=True, highlight=False)
out_console = Console(highlight=False)


def _progress() -> Progress:
    return Progress(TextColumn("[bold]{task.description}"), BarColumn(),
                    TextColumn("{task.completed}/{task.total}"), TimeElapsedColumn(),
                    console=console, transient=True, disable=not console.is_terminal)


def timing_table(report: Mapping[str, Any], names: Sequence[str] | None = None) -> Table:
    """The paper's Table 2: per segment, each performer's original and new rate (all
    performers, or those in ``names``)."""
    names = list(report["names"] if names is None else names)
    title = "Keyframe timing (paper Table 2)"
    if len(names) < len(report["names"]):
        title += ": " + ", ".join(names)
    t = Table(title=title, title_justify="left")
    t.add_column("segment", justify="right", no_wrap=True)
    t.add_column("duration s", justify="right", no_wrap=True)
    for n in names:
        label = f"{n} " if len(names) > 1 else ""   # one performer: named in the title
        t.add_column(f"{label}fps", justify="right", no_wrap=True)
        t.add_column(f"{label}×", justify="right", no_wrap=True)
        t.add_column(f"{label}✈", justify="center", no_wrap=True)
    for s in report["segments"]:
        row = [str(s["index"]) + {"tail": " tail", "head": " head"}.get(s["kind"], ""),
               f"{s['duration_s']:.3f}"]
        for n in names:
            p = s["performers"].get(n)
            if p is None:               # not playing in this segment (starts later, ended)
                row += ["–", "–", ""]
                continue
            row += [f"{p['source_fps']:.4g}→{p['fps']:.4g}", f"{p['speed']:.3f}",
                    "✈" if p["airborne"] else ""]
        t.add_row(*row)
    return t


def _fits(con: Console, table: Table) -> bool:
    wide = con.options.update(max_width=10_000)
    return con.measure(table, options=wide).maximum <= con.width


def timing_tables(report: Mapping[str, Any], con: Console) -> list[Table]:
    """Table 2 as one table when it fits the console's width (a pipe or CI has 80 columns),
    else one table per performer, so every number shows."""
    whole = timing_table(report)
    if _fits(con, whole):
        return [whole]
    return [timing_table(report, [n]) for n in report["names"]]


def error_table(report: Mapping[str, Any]) -> Table | None:
    """The paper's Table 3: relative-position error per segment, before and after (cm)."""
    m = report.get("metrics", {}).get("relative_error_cm")
    if not m:
        return None
    t = Table(title="Relative position error, cm (paper Table 3)", title_justify="left")
    for c in ("segment", "before", "after"):
        t.add_column(c, justify="right", no_wrap=True)
    for k, (b, a) in enumerate(zip(m["before"], m["after"], strict=True)):
        t.add_row(str(k + 1), "–" if b is None else f"{b:.1f}", "–" if a is None else f"{a:.1f}")
    t.add_row("sum", f"{m['before_sum']:.1f}", f"{m['after_sum']:.1f}", style="bold")
    t.add_row("mean", f"{m['before_mean']:.1f}", f"{m['after_mean']:.1f}", style="bold")
    return t


def print_summary(report: Composition | Mapping[str, Any], console: Console | None = None
                  ) -> None:
    """The paper's Table 2 and, with an evaluation, Table 3, on standard output (stacked
    per performer when too wide for the console); the fitted orientation; the warnings
    (those of one kind, three or more, as one: :func:`kinesync.terminal.grouped_warnings`).
    A crowd (:func:`kinesync.terminal.is_crowd`) gets one row per performer and a line for
    the heights and one for the turns instead. ``report``: a composition (its report) or
    report.json's dict."""
    from . import terminal
    from .composition import Composition

    rep: Mapping[str, Any] = report.report if isinstance(report, Composition) else report
    con = console or out_console
    crowd = terminal.is_crowd(rep)
    if crowd:   # one row per performer, the most changed first; the heights and turns a line
        table, rest = terminal.crowd_timing_table(rep)
        con.print(table)
        if rest:
            con.print(escape(rest))
    else:
        for t in timing_tables(rep, con):
            con.print(t)
    et = error_table(rep)
    if et is not None:
        con.print(et)
    if crowd:
        for line in terminal.crowd_lines(rep):
            con.print(escape(line))
    else:
        hs = {p["name"]: p["height_m"] for p in rep.get("performers", [])
              if isinstance(p.get("height_m"), int | float)}
        if hs:
            from .plausibility import height_line

            con.print(escape(height_line(hs)))
        for name, o in (rep.get("orientation") or {}).items():
            yaw = round(float(o["yaw_deg"]), 1) + 0.0  # + 0.0: no "-0.0°" for a turn of none
            line = f"orientation of {name}: turned {yaw:+.1f}° to fit the relations"
            con.print(escape(line))
    for w in terminal.grouped_warnings(rep.get("warnings") or []):
        con.print(warning_text(w, con.width), soft_wrap=True)


def warning_text(w: dict, width: int) -> Text:
    """A warning as the terminal shows it, wrapped at ``width`` by words (never inside a
    path or a number): "warning: <message>." with its continuation lines indented by two,
    "  what to do: <hint>." by four."""
    import textwrap

    fill = functools.partial(textwrap.fill, width=max(40, width), break_long_words=False,
                             break_on_hyphens=False)
    def end(s: str) -> str:
        return s if s.endswith((".", "?", "!")) else s + "."

    body = fill(end(f"warning: {w['message']}"), subsequent_indent="  ") + "\n" + fill(
        end(f"what to do: {w['hint']}"), initial_indent="  ", subsequent_indent="    ")
    text = Text(body)
    text.stylize("bold yellow", 0, len("warning:"))
    return text


def done_lines(first: str, wrote: str, width: int) -> list[str]:
    """``first   wrote`` on one line where it fits ``width``, else on two: the "wrote
    <folder>/ in <t> s" part is never split."""
    joined = f"{first}   {wrote}"
    return [joined] if len(joined) <= width else [first, wrote]


def collect_garbage() -> None:
    """Turn the garbage collector back on where the console script turned it off for the
    start-up (``kinesync_cli``), first moving every object made so far out of its reach
    (``gc.freeze``: the imported modules and what the loads built live to the end). A
    caller with the collector on (the Python API, the tests) is left as it is."""
    import gc

    if not gc.isenabled():
        gc.freeze()
        gc.enable()


class _EditDisplay:
    """What the terminal shows while :func:`kinesync.pipeline.edit` runs: a status line
    while the scene is composed, then a progress bar while files are written."""

    def __init__(self) -> None:
        self._status: Any = None
        self._bar: Progress | None = None
        self._task: Any = None

    def __enter__(self) -> _EditDisplay:
        self._status = console.status("composing")
        self._status.__enter__()
        return self

    def status(self, msg: str) -> None:
        if self._status is not None:
            self._status.update(msg)

    def composed(self, _result: object) -> None:
        collect_garbage()  # the loads' imports and first kernels are behind us
        if self._status is not None:
            self._status.__exit__(None, None, None)
            self._status = None
        self._bar = _progress()
        self._bar.__enter__()
        self._task = self._bar.add_task("writing", total=1)

    def tick(self, what: str, i: int, n: int) -> None:
        if self._bar is not None:
            self._bar.update(self._task, description=what, completed=i, total=n)

    def __exit__(self, *exc: Any) -> None:
        if self._status is not None:
            self._status.__exit__(*exc)
        if self._bar is not None:
            self._bar.__exit__(*exc)


def cmd_edit(args: argparse.Namespace) -> int:
    """Compose a scene into a result folder (and a USD stage)."""
    return run_edit(args.scene, args.out, preset=args.preset, force=args.force,
                    usd=args.usd, report=not args.no_report, jobs=args.jobs,
                    materialize=args.materialize, cluster=args.cluster)


def run_edit(scene: Path, out: Path, *, cluster: str | None = None, **kw: Any) -> int:
    """:func:`kinesync.edit` with the terminal's status line, progress bar and summary
    (the paper's tables, the warnings); ``cluster`` a Dask scheduler's address."""
    from .pipeline import edit

    t0 = time.perf_counter()
    client = None
    if cluster:
        from .cluster import connect

        with console.status(f"connecting to {cluster}"):
            client = connect(cluster)
        collect_garbage()  # a cluster client's event loop makes cyclic garbage all along
    try:
        with _EditDisplay() as show:
            result = edit(scene, out, client=client, progress=show.status,
                          write_progress=show.tick, on_composed=show.composed, **kw)
    finally:
        if client is not None:
            client.close()
    from .composition import Composition

    comp = Composition.of_result(result, folder=out)
    rep = comp.report
    print_summary(comp)
    first = (f"l (eq. 4) = [{', '.join(f'{x:.3f}' for x in rep['l'])}] m   "
             f"preset = {result.scene.preset}")
    for line in done_lines(first, f"wrote {out}/ in {time.perf_counter() - t0:.1f} s",
                           out_console.width):
        out_console.print(Text(line), soft_wrap=True)
    return 0


def batch_table(runs: Sequence) -> Table:
    """One row per scene of a batch: folder, duration, error before/after, time, status
    and how many warnings its result has (listed in batch.json). The headers take two
    lines, so the scene's path keeps its line where the console allows."""
    t = Table(title="Batch (error: relative position before→after, eq. 15)",
              title_justify="left")
    t.add_column("scene", overflow="fold")
    t.add_column("folder", no_wrap=True)
    for c in ("duration\ns", "error\ncm", "time\ns"):
        t.add_column(c, justify="right", no_wrap=True)
    t.add_column("status", no_wrap=True)
    t.add_column("warn-\nings", justify="right", no_wrap=True)

    def num(x: float | None, fmt: str) -> str:
        return "–" if x is None else format(x, fmt)

    for r in runs:
        err = ("–" if r.error_before_cm is None and r.error_after_cm is None else
               f"{num(r.error_before_cm, '.1f')}→{num(r.error_after_cm, '.1f')}")
        t.add_row(escape(r.scene), escape(r.folder), num(r.duration_s, ".2f"), err,
                  f"{r.seconds:.1f}", r.status if r.status == "ok" else
                  f"[red]{r.status}[/]",
                  f"[yellow]{len(r.warnings)}[/]" if getattr(r, "warnings", ()) else "–")
    return t


def cmd_batch(args: argparse.Namespace) -> int:
    """Compose many scenes, each into its own sub-folder of --out (exit 2 if any failed)."""
    from .tools.batch import BATCH_FILE, run_batch

    client = None
    if args.cluster:
        from .cluster import connect

        with console.status(f"connecting to {args.cluster}"):
            client = connect(args.cluster)
    try:
        with _progress() as bar:
            task = bar.add_task("batch", total=len(args.scenes))
            failed = 0

            def tick(run, done: int, total: int) -> None:  # noqa: ANN001
                nonlocal failed
                failed += run.status != "ok"
                bar.update(task, completed=done, total=total,
                           description=f"batch ({failed} failed)" if failed else "batch")
                if run.status != "ok":
                    console.print(f"[bold red]{run.status}:[/] {escape(run.scene)}: "
                                  f"{escape(run.message or '')}", soft_wrap=True)

            runs = run_batch(args.scenes, args.out, jobs=args.jobs, client=client,
                             preset=args.preset, force=args.force,
                             report=not args.no_report, progress=tick, usd=args.usd)
    finally:
        if client is not None:
            client.close()
    out_console.print(batch_table(runs))
    bad = [r for r in runs if r.status != "ok"]
    out_console.print(f"{len(runs) - len(bad)} of {len(runs)} scenes composed into "
                      f"{escape(str(args.out))}/ (see {BATCH_FILE})")
    if any(r.status == "error" for r in runs):
        return 1
    return 2 if bad else 0


def _export_usd(result: Path, usd: Path, force: bool, chunk: int | None) -> None:
    from .composition import Composition
    from .export.usd import CHUNK_FRAMES, check_target, export_usd

    check_target(usd, force)   # before the folder is read
    comp = Composition.read(result)

    with _progress() as bar:
        task = bar.add_task("USD", total=1)

        def tick(what: str, i: int, n: int) -> None:
            bar.update(task, description=what, completed=i, total=n)

        export_usd(comp, usd, force=force, progress=tick,
                   chunk_frames=CHUNK_FRAMES if chunk is None else chunk)


def cmd_export(args: argparse.Namespace) -> int:
    """Write an existing result folder as one USD stage."""
    t0 = time.perf_counter()
    _export_usd(args.result, args.usd, args.force, args.chunk_frames)
    console.print(f"wrote {args.usd} in {time.perf_counter() - t0:.1f} s")
    return 0


def cmd_check(args: argparse.Namespace) -> int:
    """Read a result folder with every check the readers run (its files against their
    published schemas, then what relates them); exit 2 naming the first problem."""
    from .result_folder import read_result

    folder = read_result(args.result)
    rep = folder.report
    meshes = sum(p.mesh is not None for p in folder.performers)
    if args.json:
        print(json.dumps({"result": str(folder.path), "ok": True, "schema": rep["schema"],
                          "kinesync": rep["kinesync"], "performers": folder.names,
                          "output_frames": len(folder.times), "mesh_timelines": meshes}))
        return 0
    files = (f"report.json and {meshes} mesh timeline{'s' * (meshes > 1)} satisfy their "
             "schemas" if meshes else "report.json satisfies its schema")
    out_console.print(Text(
        f"{folder.path}: a kinesync result (layout version {rep['schema']}, made by kinesync "
        f"{rep['kinesync']}): {len(folder.names)} performers, {len(folder.times)} output "
        f"frames; {files}, every file it names is inside the folder"), soft_wrap=True)
    return 0


def cmd_schema(args: argparse.Namespace) -> int:
    """Print (or write) the published JSON Schema of report.json or timeline.json."""
    from .contract import SCHEMA_DIR, SCHEMA_FILES

    text = (SCHEMA_DIR / SCHEMA_FILES[args.file]).read_text(encoding="utf-8")
    if args.out is None:
        sys.stdout.write(text)
        return 0
    from .io.files import write_output

    write_output(args.out, text.encode("utf-8"), force=args.force)
    console.print(f"wrote {args.out}")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    """Recompute the metrics and the report of an existing result folder."""
    from . import evaluate_result

    with console.status("evaluating") as status:
        rep = evaluate_result(args.scene, args.out, preset=args.preset,
                              report=not args.no_report,
                              progress=lambda msg: status.update(msg))
    print_summary(rep)
    out_console.print(f"updated report.json{'' if args.no_report else ' and report.html'} "
                      f"in {args.out}/")
    return 0


def cmd_synth(args: argparse.Namespace) -> int:
    """Turn a BVH take into a synthetic 3D video (per-frame meshes)."""
    from .tools.demo import synth_video
    from .units import metres_per_unit

    try:
        mpu = metres_per_unit(args.units)
    except ValueError as e:
        raise InputError(str(e), where="--units") from None
    if args.format == "splat":  # 3D Gaussian splats on the same body (tools/splat.py)
        from .tools.splat import synth_splats

        paths = synth_splats(args.bvh, mpu, args.out, seed=args.seed, voxel=args.voxel,
                             force=args.force)
    else:
        paths = synth_video(args.bvh, mpu, args.out, fmt=args.format, seed=args.seed,
                            voxel=args.voxel, force=args.force)
    console.print(f"wrote {len(paths)} {args.format.upper()} frames to {args.out}/")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from .tools.demo import make_demo

    out = Path(args.out)
    scene = make_demo(out / "input", seed=args.seed, force=args.force)
    console.print(f"demo inputs written to {scene.parent}/ (scene: {scene})")
    return run_edit(scene, out / "result", preset=args.preset, force=True)


def cmd_view(args: argparse.Namespace) -> int:
    """Serve a result folder in the browser, or write it as one self-contained HTML file."""
    from .viewer import export_html, serve

    if args.export is not None:
        with _progress() as bar:
            task = bar.add_task("reading the scene", total=1)

            def tick(what: str, i: int, n: int) -> None:
                bar.update(task, description=what, completed=i, total=n)

            out = export_html(args.result, args.export, progress=tick, force=args.force)
        print(f"wrote {out} (self-contained; open it in a browser, no server needed)")
        return 0
    serve(args.result, host=args.host, port=args.port, open_browser=args.open)
    return 0


def cmd_make_benchmark(args: argparse.Namespace) -> int:
    """Simulate a separate capture from a together-captured pair (a benchmark scene)."""
    import json

    from .tools.benchmark import simulate_separate

    a_frames = slice(args.trim_first, None) if args.trim_first else None
    scene = simulate_separate(args.a, args.b, seed=args.seed, difficulty=args.difficulty,
                              units=args.units, out_dir=args.out, a_frames=a_frames,
                              up=args.up, force=args.force)
    rec = json.loads((scene.parent / "benchmark.json").read_text())
    print(f"benchmark scene written to {scene} (seed {args.seed}, {args.difficulty}); "
          f"B turned {rec['place']['yaw_deg']:.1f}°, shifted "
          f"{rec['place']['shift_length_m']:.2f} m, tempo "
          f"{rec['warp']['tempo_min']:.2f}–{rec['warp']['tempo_max']:.2f}, "
          f"{len(rec['keyframes']['A'])} keyframes; choices in benchmark.json")
    return 0


def _take_files(scene: Path, data: Any) -> list[Path]:
    """The scene file and what its performers read (BVH files, mesh frames' folders): the
    inputs an output file must never be."""
    out = [Path(scene)]
    base = Path(scene).parent
    for p in (data.get("performers") if isinstance(data, dict) else None) or []:
        if not isinstance(p, dict):
            continue
        if isinstance(p.get("bvh"), str):
            out.append(base / p["bvh"])
        if isinstance(p.get("mesh"), str):
            m = base / p["mesh"]
            out.append(m if m.is_dir() else m.parent)
    return out


def cmd_suggest(args: argparse.Namespace) -> int:
    """Candidate keyframe pairs from the motion itself, as a table and a TOML snippet."""
    from .scene import load_scene
    from .tools.suggest import snippet, suggest

    if args.max < 1:
        raise InputError(f"--max must be at least 1, got {args.max}", where="--max")
    from .scene import read_tables
    from .tools.suggest import is_bare, starter

    data = read_tables(args.scene)
    what = "scene snippet"
    notes: list[tuple[str, str]] = []
    if is_bare(data):      # only the takes: a complete starter scene
        out_dir = Path(args.out).parent if args.out is not None else None
        st = starter(data, args.scene, out_dir=out_dir, n_max=args.max)
        text, what, sugs, notes = st.text.rstrip("\n"), "starter scene", st.pairs, st.notes
    else:
        scene = load_scene(args.scene)
        sugs = [suggest(scene, n_max=args.max)]
        text = snippet(sugs[0], scene)
    if args.out is None:
        _print_suggestions(sugs, notes)
        print()
        print(text)
        return 0
    out = Path(args.out)
    if out.is_dir():
        raise InputError("--out names a folder; give a file name, e.g. snippet.toml",
                         file=out)
    from .tools.scene_file import write_text

    write_text(out, text + "\n", force=args.force, inputs=_take_files(args.scene, data))
    _print_suggestions(sugs, notes)
    print(f"\n{what} written to {out}")
    return 0


def _print_suggestions(sugs: list[Any], notes: list[tuple[str, str]]) -> None:
    """The suggested pairs of each pair of performers, then the notes (lengths, speeds,
    heights), as warnings."""
    from .tools.suggest import table

    for i, sug in enumerate(sugs):
        if len(sugs) > 1:
            print(("\n" if i else "") + f"{sug.names[0]} and {sug.names[1]}:")
        print(table(sug, out_console.width))
    for message, hint in notes:
        print()
        out_console.print(warning_text({"message": message, "hint": hint},
                                       out_console.width), soft_wrap=True)


def cmd_new(args: argparse.Namespace) -> int:
    """A starter scene from two takes: performers named, units and up guessed or given,
    keyframes and relations suggested (as ``suggest`` on a bare scene)."""
    from .io.files import check_output_file
    from .tools.scene_file import write_text
    from .tools.suggest import new_scene_tables, starter

    out = Path(args.out)
    if out.is_dir() and not out.is_symlink():
        raise InputError("--out names a folder; give a file name, e.g. scene.toml",
                         file=out, where="--out")
    if args.max < 1:
        raise InputError(f"--max must be at least 1, got {args.max}", where="--max")
    inputs = _new_inputs(args.takes)
    # before any work: never a take (nor through a link to one, nor inside a take's frames)
    check_output_file(out, force=args.force, inputs=inputs, where="--out")
    data = new_scene_tables(list(args.takes), out.parent, names=args.names,
                            units=args.units, fps=args.fps, up=args.up,
                            least=1 if args.crowd else 2)
    if args.crowd:
        return _write_crowd(args, data, out)
    st = starter(data, out, out_dir=out.parent, n_max=args.max)
    from .plausibility import height_line

    write_text(out, st.text, force=args.force, inputs=inputs)
    _print_suggestions(st.pairs, st.notes)
    guessed = ", ".join(f"{p['name']}: {p['units']}" for p in data["performers"])
    print(f"\n{height_line(st.heights)}")
    print(f"starter scene written to {out} (up = {data['scene']['up']}; units {guessed})")
    print(f"next: kinesync edit {out} --out result/ && kinesync view result/")
    return 0


def _new_inputs(takes: Sequence[Path]) -> list[Path]:
    """What ``new`` reads: each BVH file, and each mesh take's folder of frames (the folder
    given, or a pattern's folder)."""
    from .io.meshseq import sequence_folder

    return [sequence_folder(str(t), Path(".")) if any(c in str(t) for c in "*?[%")
            else Path(t) for t in takes]


def _write_crowd(args: argparse.Namespace, data: dict[str, Any], out: Path) -> int:
    """``new --crowd N``: the crowd scene of :mod:`kinesync.tools.crowd` from the takes."""
    from .tools import crowd
    from .tools.scene_file import write_text

    crowd.check_options(args.crowd, args.layout, args.spacing, args.meet, args.rounds)
    takes = crowd.load_crowd_takes(data, out)
    contact = None
    if args.contact:
        joints = [j.strip() for j in args.contact.split(",")]
        if len(joints) != 2 or not all(joints):
            raise InputError(f"two joints, one of each performer, not {args.contact!r}",
                             where="--contact", hint="e.g. --contact rHand,lHand")
        contact = (joints[0], joints[1])
    tables = crowd.crowd_tables(data, takes, args.crowd, layout=args.layout,
                                spacing=args.spacing, meet_m=args.meet, rounds=args.rounds,
                                contact=contact, gap=args.gap, shared=args.shared)
    n_events = len(tables.get("events", ())) or len(tables.get("relations", ()))
    what = ("shared keyframes, every relation to the first" if args.shared
            else f"{n_events} meetings of neighbours in {args.rounds} rounds")
    comment = (f"kinesync new --crowd: {args.crowd} performers on a {args.layout} from "
               f"{len(takes)} take{'s' if len(takes) != 1 else ''} ({what}); see "
               "docs/usage.md, \"A crowd\"")
    write_text(out, crowd.crowd_text(tables, comment), force=args.force,
               inputs=_new_inputs(args.takes))
    print(f"crowd scene written to {out}: {args.crowd} performers, {what}")
    print(f"next: kinesync edit {out} --out result/ && kinesync view result/")
    return 0


def cmd_kernels(args: argparse.Namespace) -> int:
    """Say where numba caches the file kernels and whether they are compiled there
    (stdout); ``--build`` compiles them into the cache (its progress on stderr)."""
    from .tools import kernels as cache

    if args.build or args.force:
        if cache.warm() and not args.force:
            out_console.print("kernels: compiled in numba's cache already")
            return 0
        console.print("compiling kinesync's kernels into numba's cache (about 70 s on two cores "
                      "when none is cached)")
        cache.build(say=lambda line: console.print(line, soft_wrap=True))
        return 0
    st = cache.status()
    if args.json:
        print(json.dumps(st, indent=1))
    else:
        if st["warm"]:
            n = sum(len(v) for v in st["kernels"].values())
            line = (f"{len(st['kernels'])} kernels, {n} signatures, {st['bytes'] / 1e6:.0f} "
                    f"MB, compiled {st['built']} in {st['compile_s']:.0f} s")
        else:
            line = ("not every kernel is compiled (kinesync kernels --build; else each "
                    "compiles on its first call)")
        stale = f"\nstale: {len(st['stale'])} folders of other sources" if st["stale"] else ""
        out_console.print(f"kernels: {st['backend']}\ncache: {line}{stale}", soft_wrap=True)
    return 0 if st["warm"] or not args.check else 1


def cmd_studio(args: argparse.Namespace) -> int:
    """Author a scene in the browser (``kinesync studio``)."""
    from . import open_studio

    open_studio(args.scene, port=args.port, open_browser=not args.no_browser)
    return 0


class _Version(argparse.Action):
    """``--version``: kinesync's version, and how its file kernels run
    (``kinesync.io.kernel.backend``: numba's JIT, its cache, and whether it is warm)."""

    def __init__(self, option_strings: list[str], dest: str, **kwargs: Any) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS,
                         help="show the version and how the file kernels run, and exit")

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: Any, option_string: str | None = None) -> None:
        from .io.kernel import backend
        from .tools.kernels import warm

        # warm as `kinesync kernels` says it: every kernel file as the build wrote it
        print(f"kinesync {__version__}\nkernels: {backend(warm=warm())}")  # stdout
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="kinesync",
        description="Compose separately captured performers (BVH skeletons, 3D video mesh "
                    "sequences) into one scene: only root trajectories and playback speed "
                    "are edited, so the captured meshes are never deformed.")
    p.add_argument("--version", action=_Version)
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    e = sub.add_parser("edit", help="compose a scene file into a result folder",
                       description="Run the method on SCENE (TOML, see docs/usage.md) and write "
                                   "report.json, edited BVH, root and timeline CSVs, the "
                                   "report and edited mesh frames into --out.")
    e.add_argument("scene", type=Path, help="scene file (TOML)")
    e.add_argument("--out", "-o", type=Path, required=True, help="result folder to write")
    e.add_argument("--preset", choices=PRESETS, default=None,
                   help="'paper' reproduces the paper exactly (integer fps rates as its "
                        "Table 2; no orientation fit, contact hold or rate ramp); 'default' "
                        "adds them (see docs/usage.md); default: the scene's [scene] preset, "
                        "else 'default'")
    e.add_argument("--force", action="store_true", help="replace an existing --out folder")
    e.add_argument("--no-report", action="store_true", help="skip report.html and plots")
    e.add_argument("--jobs", "-j", type=int, default=None,
                   help="workers for the mesh frames, read and rewritten (default: all cores, "
                        "fewer when the frames are too big for the memory)")
    e.add_argument("--materialize", action="store_true",
                   help="also write a constant-rate mesh sequence at the output fps")
    e.add_argument("--cluster", metavar="ADDRESS", default=None,
                   help="Dask scheduler (tcp://HOST:8786) whose workers read and rewrite the "
                        "mesh frames; they must see the inputs and --out at the same paths")
    e.add_argument("--usd", type=Path, default=None, metavar="OUT.usdc",
                   help="also write the composed scene as one USD stage (.usdc binary, "
                        ".usda text, .usd either); --force replaces it")
    e.set_defaults(func=cmd_edit)

    b = sub.add_parser("batch", help="compose many scenes, each into a sub-folder of --out",
                       description="Compose every SCENE into its own sub-folder of --out "
                                   "(named after the scene file, or its folder for "
                                   "scene.toml), locally in parallel or on a Dask cluster. "
                                   "A bad scene does not stop the others; --out/batch.json "
                                   "lists every scene's status. Exit 2 if any scene failed.")
    b.add_argument("scenes", type=Path, nargs="+", metavar="SCENE", help="scene files (TOML)")
    b.add_argument("--out", "-o", type=Path, required=True, help="folder of the results")
    b.add_argument("--jobs", "-j", type=int, default=None,
                   help="scenes composed at once, >= 1 (default and 0: one per core; 1: "
                        "one after another, each with a pool for its mesh frames)")
    b.add_argument("--cluster", metavar="ADDRESS", default=None,
                   help="Dask scheduler (tcp://HOST:8786): each scene is one task on its "
                        "workers (shared filesystem, as for edit --cluster)")
    b.add_argument("--preset", choices=PRESETS, default=None,
                   help="preset for every scene (default: each scene's [scene] preset)")
    b.add_argument("--force", action="store_true",
                   help="replace existing result sub-folders")
    b.add_argument("--no-report", action="store_true", help="skip report.html and plots")
    b.add_argument("--usd", action="store_true",
                   help="also write each result as one USD stage, <sub-folder>/scene.usdc")
    b.set_defaults(func=cmd_batch)

    x = sub.add_parser("export", help="write a result folder as one USD stage",
                       description="Write the composed scene of RESULT (the --out folder of "
                                   "`kinesync edit`) as one USD stage: skeletons as UsdSkel, "
                                   "3D video as time-sampled meshes, keyframes as time "
                                   "markers, relations as guide lines. Opens in Blender, "
                                   "usdview, Houdini (see docs/usd-export.md).")
    x.add_argument("result", type=Path, help="result folder written by `kinesync edit`")
    x.add_argument("--usd", type=Path, required=True, metavar="OUT.usdc",
                   help="stage to write: .usdc (binary), .usda (text) or .usd")
    x.add_argument("--force", action="store_true", help="replace an existing stage")
    x.add_argument("--chunk-frames", type=int, default=None, metavar="N",
                   help="output frames per value-clip layer of a long mesh sequence "
                        "(default 120; 0 writes everything into one layer)")
    x.set_defaults(func=cmd_export)

    v = sub.add_parser("evaluate", help="recompute metrics and report of an existing result",
                       description="Recompute report.json's metrics and report.html/PNGs for "
                                   "an existing result folder (the edited files are left as "
                                   "they are). SCENE must be the scene the result was made "
                                   "from: when its settings, its input files (SHA-256) or "
                                   "the preset differ from what report.json records, nothing "
                                   "is written and the exit status is 2. Comments, the scene "
                                   "file's location and its [evaluation] table may differ.")
    v.add_argument("scene", type=Path, help="the scene file the result was made from")
    v.add_argument("--out", "-o", type=Path, required=True, help="existing result folder")
    v.add_argument("--preset", choices=PRESETS, default=None,
                   help="the preset the result was made with (default: the one report.json "
                        "records); a different one is refused, since the files in --out "
                        "were made with the recorded one")
    v.add_argument("--no-report", action="store_true", help="only report.json")
    v.set_defaults(func=cmd_evaluate)

    d = sub.add_parser("demo", help="generate the built-in demo scene and compose it",
                       description="Write a small generated two-performer scene into "
                                   "OUT/input and its composition into OUT/result.")
    d.add_argument("--out", "-o", type=Path, default=Path("demo"), help="demo folder")
    d.add_argument("--seed", type=int, default=7, help="seed of the demo's random shift")
    d.add_argument("--preset", choices=PRESETS, default=None,
                   help="compose the demo with this preset (default: 'default')")
    d.add_argument("--force", action="store_true",
                   help="replace input files in OUT/input that differ from the demo's (a "
                        "scene saved by the studio); identical ones are left as they are")
    d.set_defaults(func=cmd_demo)

    y = sub.add_parser("synth", help="make a synthetic 3D video (mesh per frame) from a BVH",
                       description="Turn a BVH take into a per-frame mesh sequence like a "
                                   "real capture: a capsule body around the bones, re-meshed "
                                   "by marching cubes every frame (topology differs per "
                                   "frame), per-vertex colour, in the BVH's units.")
    y.add_argument("bvh", type=Path, help="input BVH")
    y.add_argument("--out", "-o", type=Path, required=True, help="folder for frame_NNNNN.*")
    y.add_argument("--units", default="m", help="length unit of the BVH (default m)")
    y.add_argument("--format", choices=(*MESH_FORMATS, "splat"), default="ply",
                   help="mesh file format of the frames (default ply; splat: 3D Gaussian "
                        "splat PLYs on the same body)")
    y.add_argument("--voxel", type=float, default=0.025, help="voxel size, metres")
    y.add_argument("--seed", type=int, default=0, help="seed of the per-frame grid jitter")
    y.add_argument("--force", action="store_true",
                   help="replace frames in --out that differ from the ones written "
                        "(identical ones are left as they are)")
    y.set_defaults(func=cmd_synth)

    w = sub.add_parser(
        "view", help="watch a result in the browser (before / after)",
        description="Show a result folder in the browser: both performers in one 3D scene "
                    "with a timeline (play, scrub, step, speed, loop, keyframe markers), the "
                    "before/after toggle and a translucent ghost of the unedited scene, root "
                    "paths on the floor and the desired relations at keyframes as arrows. "
                    "Serves on loopback until Ctrl-C, or writes one self-contained HTML file "
                    "with --export.",
        epilog="Keys in the page: Space play/pause, Left/Right step one frame, B before/after, "
               "G ghost. Mesh performers stream their frames from the server; an exported "
               "file holds them inline (every k-th frame when they are large).")
    w.add_argument("result", type=Path, help="result folder written by 'kinesync edit --out'")
    w.add_argument("--export", "-e", type=Path, default=None, metavar="FILE",
                   help="write a self-contained HTML file instead of serving")
    w.add_argument("--force", action="store_true",
                   help="replace an existing --export file")
    w.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1; anything else exposes the "
                        "scene on the network)")
    w.add_argument("--port", "-p", type=int, default=0,
                   help="port to listen on (default 0: a free port, printed)")
    w.add_argument("--open", action="store_true", help="open the page in the default browser")
    w.set_defaults(func=cmd_view)

    b = sub.add_parser(
        "make-benchmark",
        help="simulate a separate capture from a together-captured pair (benchmark scene)",
        description="From a together-captured pair A, B (same clock) write OUT/A.bvh, "
                    "OUT/B.bvh (B with a seeded time warp of up to ±20 % tempo, a turn of "
                    "up to ±20° and a shift of up to 1 m; with --difficulty hard also a slow "
                    "drift), the references A_together.bvh and B_together.bvh, scene.toml "
                    "with keyframes at interaction moments and the true relations, and "
                    "benchmark.json with every random choice.")
    b.add_argument("a", type=Path, help="performer A of the together capture (.bvh/.bvh.gz)")
    b.add_argument("b", type=Path, help="performer B of the together capture")
    b.add_argument("--seed", type=int, required=True, help="seed of every random choice")
    b.add_argument("--out", "-o", type=Path, required=True, help="folder to write")
    b.add_argument("--difficulty", choices=DIFFICULTIES, default="easy",
                   help="'hard' adds a slow drift of B's path (default: easy)")
    b.add_argument("--units", type=float, default=0.0254 / 0.45,
                   help="metres per file unit (default: CMU units, 0.0254/0.45; salsa ≈ 1.3)")
    b.add_argument("--up", choices=UP_AXES_NAMES, default="y", help="up axis (default y)")
    b.add_argument("--trim-first", type=int, default=0,
                   help="drop this many frames at the start of both takes (CMU 18_01/19_01: "
                        "1, the converter's T-pose frame)")
    b.add_argument("--force", action="store_true",
                   help="replace files in --out that differ from the ones written "
                        "(identical ones are left as they are)")
    b.set_defaults(func=cmd_make_benchmark)

    g = sub.add_parser(
        "suggest", help="propose candidate keyframe pairs from the motion itself",
        description="Find moments of interaction in each performer's take alone (a hand "
                    "that stops after a fast reach, a hand furthest out, takeoff and "
                    "landing, the root stopping, starting or slowing), match them in order "
                    "between the two performers by normalised time and kind, and print "
                    "frame, time and reason of each pair, then a TOML snippet (keyframes "
                    "per performer and [[relations]] placeholders with the current B - A "
                    "root vector) to paste into the scene. A scene whose performers have "
                    "only their take (bvh/mesh and units: no keyframes or no relations) "
                    "gets a complete starter scene instead, which `kinesync edit` "
                    "composes as it stands (`kinesync new` makes one from two files).")
    g.add_argument("scene", type=Path, help="scene file (TOML) with two performers")
    g.add_argument("--out", "-o", type=Path, default=None,
                   help="write the snippet to this file (default: print it)")
    g.add_argument("--force", action="store_true", help="replace an existing --out file")
    g.add_argument("--max", type=int, default=12,
                   help="most keyframes to suggest besides frame 0 (default 12, as in the "
                        "paper's experiment)")
    g.set_defaults(func=cmd_suggest)

    nw = sub.add_parser(
        "new", help="a starter scene from two takes (keyframes and relations suggested), "
                    "or a crowd of them (--crowd N)",
        description="Write a scene for two takes (a .bvh file, or a folder or pattern of "
                    "mesh frames with --fps): performers named A and B (or --names), "
                    "units guessed from the standing height (or --units), the up axis "
                    "guessed from a skeleton (or --up), and the keyframe pairs and "
                    "relations that `kinesync suggest` finds, each commented with why. "
                    "With --crowd N: N performers playing the takes in turn, on a ring or "
                    "a grid, meeting their neighbours in rounds of [[events]]. "
                    "`kinesync edit` composes it as it stands.")
    nw.add_argument("takes", type=Path, nargs="+",
                    help="two or more takes (BVH, or mesh frames); with three or more each "
                         "meets the next in [[events]]")
    nw.add_argument("--out", "-o", type=Path, required=True, help="the scene file to write")
    nw.add_argument("--names", nargs="+", default=None, metavar="NAME",
                    help="the performers' names, one per take (default A B C ...)")
    nw.add_argument("--units", nargs="+", default=None, metavar="UNIT",
                    help="length unit for both takes, or one per take (m, cm, mm, inch, "
                         "ft, cmu or metres per unit; default: guessed)")
    nw.add_argument("--up", choices=UP_AXES_NAMES, default=None,
                    help="up axis (default: the axis a skeleton is tallest along, else y)")
    nw.add_argument("--fps", type=float, default=None,
                    help="frame rate of a mesh-frame take (a BVH has its own)")
    nw.add_argument("--max", type=int, default=12,
                    help="most keyframes to suggest besides frame 0 (default 12)")
    nw.add_argument("--force", action="store_true", help="replace an existing --out file")
    cr = nw.add_argument_group(
        "a crowd", "with --crowd N: N performers that play the takes in turn, on a ring or a "
        "grid, each meeting its neighbours in rounds of [[events]] (no suggestions)")
    cr.add_argument("--crowd", type=int, default=None, metavar="N",
                    help="write a crowd of N performers (one take is enough)")
    cr.add_argument("--layout", choices=("ring", "grid"), default="ring",
                    help="where they stand (default ring)")
    cr.add_argument("--spacing", type=float, default=2.0, metavar="M",
                    help="metres between neighbours' places (default 2)")
    cr.add_argument("--meet", type=float, default=None, metavar="M",
                    help="metres between the roots at a meeting (default: the spacing)")
    cr.add_argument("--rounds", type=int, default=4,
                    help="rounds of meetings (default 4; a grid needs 4)")
    cr.add_argument("--contact", default=None, metavar="JOINT,JOINT",
                    help="meet by a contact of these joints instead of a distance")
    cr.add_argument("--gap", type=float, default=0.0, metavar="M",
                    help="the contact's gap (m)")
    cr.add_argument("--shared", action="store_true",
                    help="shared keyframes at the rounds, every relation to the first "
                         "performer (their places' offsets) instead of meetings")
    nw.set_defaults(func=cmd_new)

    c = sub.add_parser("check", help="check a result folder against its published schemas",
                       description="Read RESULT with every check that view, export and "
                                   "evaluate run: report.json and each mesh timeline.json "
                                   "against their JSON Schemas (docs/schema/), then the "
                                   "names, frames and files that relate them. Exit 0 when "
                                   "it is a kinesync result this version reads, 2 naming "
                                   "the file and the field otherwise.")
    c.add_argument("result", type=Path, help="result folder written by `kinesync edit`")
    c.add_argument("--json", action="store_true", help="say it as one line of JSON")
    c.set_defaults(func=cmd_check)

    sc = sub.add_parser("schema", help="print the JSON Schema of report.json or timeline.json",
                        description="The published JSON Schema (draft 2020-12) of a result "
                                    "folder's report.json (`report`) or of a mesh "
                                    "performer's timeline.json (`timeline`), generated from "
                                    "kinesync's types: what a downstream tool validates a "
                                    "result with.")
    sc.add_argument("file", choices=("report", "timeline"), nargs="?", default="report",
                    help="which file's schema (default: report)")
    sc.add_argument("--out", type=Path, default=None, metavar="FILE",
                    help="write it to FILE instead of standard output")
    sc.add_argument("--force", action="store_true", help="replace an existing FILE")
    sc.set_defaults(func=cmd_schema)

    k = sub.add_parser("kernels", help="the file kernels' cache; compile them into it",
                       description="Say where numba caches kinesync's file kernels (the OBJ, "
                                   "PLY, BVH and number parsers and writers) and whether "
                                   "every kernel the commands call is compiled there. They "
                                   "compile on first use (about 70 s for all of them on two cores, "
                                   "once per change of their sources or of numba); --build "
                                   "does it ahead of the first command, as scripts/setup.sh "
                                   "does.")
    k.add_argument("--build", action="store_true",
                   help="compile every kernel into the cache unless it is warm")
    k.add_argument("--force", action="store_true",
                   help="run --build even when the cache is warm (it checks it again)")
    k.add_argument("--check", action="store_true",
                   help="exit 1 unless the cache is warm")
    k.add_argument("--json", action="store_true",
                   help="print the status as JSON (backend, folder, warm, bytes, stale "
                        "folders, and the build's date, numba version, compile seconds, "
                        "kernels and their signatures)")
    k.set_defaults(func=cmd_kernels)

    s = sub.add_parser("studio", help="author a scene in the browser and recompose it live",
                       description="Open SCENE in a local web app (127.0.0.1 only): each "
                                   "performer's take on its own timeline with suggested "
                                   "keyframes, keyframes and relations to edit (drag a "
                                   "performer on the floor or type the offset), Compose "
                                   "(the same code as 'kinesync edit', before/after and "
                                   "metrics), undo/redo and Save (comments and layout kept). "
                                   "Prints the URL with its session token.")
    s.add_argument("scene", type=Path, help="scene file (TOML) to author; Save rewrites it")
    s.add_argument("--port", "-p", type=int, default=0,
                   help="port on 127.0.0.1 (default 0: a free port, printed)")
    s.add_argument("--no-browser", action="store_true",
                   help="only print the URL, do not open a browser")
    s.set_defaults(func=cmd_studio)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    old = None
    try:
        old = _catch_sigterm()   # inside the try: a Ctrl-C from the first moment is 130
        parser = build_parser()
        args = parser.parse_args(argv)
        if not getattr(args, "func", None):
            parser.print_help()
            return 2
        if args.func is not cmd_edit:
            collect_garbage()
        return int(args.func(args))
    except KinesyncError as e:
        console.print(f"[bold red]error:[/] {escape(str(e))}", markup=True, soft_wrap=True)
        return 2
    except Terminated:
        console.print("terminated")
        return 143
    except KeyboardInterrupt:
        console.print("interrupted")
        return 130
    except OSError as e:  # the system refused (disk full, permissions, ...): not a bug
        where = f"{e.filename}: " if e.filename else ""
        console.print(f"[bold red]error:[/] {escape(where + (e.strerror or str(e)))}",
                      markup=True, soft_wrap=True)
        return 2
    finally:
        if old is not None:
            signal.signal(signal.SIGTERM, old)


class Terminated(KeyboardInterrupt):
    """SIGTERM, handled exactly as Ctrl-C (staging folder removed, workers stopped); the
    CLI then exits with 143 (128 + SIGTERM)."""


def _on_sigterm(_signum: int, _frame: object) -> None:
    signal.signal(signal.SIGTERM, signal.SIG_IGN)  # a second one must not cut the cleanup
    raise Terminated()


def _catch_sigterm() -> Any:
    if threading.current_thread() is not threading.main_thread():
        return None
    _deliver_interrupts_raised_in_callbacks()
    return signal.signal(signal.SIGTERM, _on_sigterm)


def _deliver_interrupts_raised_in_callbacks() -> None:
    """A Ctrl-C (or SIGTERM) that lands while C code calls back into Python (llvmlite's
    object-cache callback, as numba loads a kernel) cannot leave the callback: Python
    prints it as an ignored exception with a traceback and runs on. Deliver it again to
    the main thread instead, where the CLI ends quietly with 130 (or 143)."""
    previous = sys.unraisablehook

    def hook(unraisable: Any) -> None:
        exc = unraisable.exc_value
        if isinstance(exc, KeyboardInterrupt):
            import _thread

            # not from here: the hook runs inside the callback too, where the interrupt
            # would be raised at once and be unraisable again (a traceback); a thread hands
            # it to the main thread, which takes it once the callback has returned
            sig = signal.SIGTERM if isinstance(exc, Terminated) else signal.SIGINT
            t = threading.Timer(0.005, _thread.interrupt_main, args=(sig,))
            t.daemon = True
            t.start()
            return
        previous(unraisable)

    if not getattr(previous, "kinesync_redelivers", False):
        hook.kinesync_redelivers = True  # type: ignore[attr-defined]
        sys.unraisablehook = hook


if __name__ == "__main__":
    sys.exit(main())
