"""Benchmark on every together-captured pair in ../shared/data (protocol: data/README.md).

For each pair and difficulty (easy, hard) a separate capture of B is simulated with a fixed,
printed seed (kinesync.tools.benchmark.simulate_separate, scene files in a temporary folder), then
composed with ``--preset paper`` and with the default preset (also without its ``[path]
clearance``). One table: relative error
(eq. 15-17, mean over segments, cm) before and after, and the mean horizontal speed of
contact feet (cm/s, kinesync.metrics.foot_skate, mean over both performers' contact steps)
before and after, all measured in this run; a second table: what ``[path] clearance``
costs and buys, the default preset without and with it (and, with ``--against SRC``,
with it as another checkout's ``src/`` composes it, in the same run): the foot slide the
edit adds (metrics' ``added_slide_cm``, both performers), the relative error, the share of
output instants where a body reaches more than 2 cm deeper into the partner's torso than
in the together capture (kinesync.method.clearance.pulled_clearance: a limb counts where
wholly inside) and where any capsules overlap more than 2 cm deeper, the deepest torso
excess, and the compose time (the takes loaded, median of ``--repeat``).

    PYTHONPATH=src python bench/real_pairs.py [--quick] [--clearance] [--against ../old/src]

``--clearance``: the second table alone (the default preset with and without clearance).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import kinesync
from kinesync.scene import DEFAULT_HOLD
from kinesync.tools.benchmark import simulate_separate
from kinesync.tools.suggest import suggestion_error

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data" / "cmu"
CMU_UNITS = 0.0254 / 0.45
SALSA_UNITS = 1.3
SEEDS = {"easy": 1, "hard": 1}  # same seed: hard = easy + the drift (drawn last)


def pairs(quick: bool) -> list[tuple[str, Path, Path, float, slice | None]]:
    d = DATA / "interaction_18_19"
    out = [("18_01/19_01", d / "18_01.bvh", d / "19_01.bvh", CMU_UNITS, slice(1, None))]
    takes = [1] if quick else range(1, 8)
    for k in takes:
        s = DATA / "salsa_60_61"
        out.append((f"60_{k:02d}/61_{k:02d}", s / f"60_{k:02d}_scaled.bvh.gz",
                    s / f"61_{k:02d}_scaled.bvh.gz", SALSA_UNITS, None))
    return out


def skate_mean(fs: dict, which: str) -> float:
    """Mean contact-foot speed over all contact steps of all performers (cm/s)."""
    n = sum(v["contact_steps"] for v in fs.values())
    s = sum(v["mean_speed_cm_s"][which] * v["contact_steps"] for v in fs.values()
            if v["contact_steps"])
    return s / n if n else float("nan")


def truth_clearance(sc: kinesync.Scene) -> tuple[np.ndarray, np.ndarray]:
    """Clearance (any capsules, torsos) per frame of the together capture (the scene's
    ``[evaluation] reference``), with the scene's capsules (kinesync.method.clearance)."""
    from kinesync.evaluate import reference_clearance

    return reference_clearance(sc)


def excess_overlap(r: kinesync.Result, truth: tuple[np.ndarray, np.ndarray]) -> dict:
    """Overlap of the composition beyond the together capture's at the same instant (A's
    frame a(τ) is the capture's frame, spec §2.5): the share of output instants where the
    bodies (any capsules) or the torsos overlap more than 2 cm deeper than in the capture,
    and the deepest such excess of the torsos (cm)."""
    from kinesync.timeline import source_frames_at

    assert r.clearance is not None
    pair = r.clearance["after"]["pairs"][f"{r.names[0]}|{r.names[1]}"]
    out = {}
    for key, ref, col in (("any", truth[0], "distance_m"), ("torso", truth[1],
                                                            "torso_distance_m")):
        d = np.array([np.nan if x is None else x for x in pair[col]])
        a = np.rint(source_frames_at(r.performers[0].after.frame_times,
                                     np.arange(len(d)) / r.scene.output_fps))
        ok = np.isfinite(a) & np.isfinite(d)
        ex = np.maximum(0.0, -d[ok]) - np.maximum(0.0, -ref[a[ok].astype(int)])
        out[f"{key}_share"] = float(np.mean(ex > 0.02)) if ex.size else 0.0
        out[f"{key}_worst_cm"] = float(max(0.0, ex.max()) * 100.0) if ex.size else 0.0
    return out


def timed_compose(sc: kinesync.Scene, repeat: int) -> tuple[kinesync.Result, float]:
    """The composition of ``sc`` and the median time (s) of ``repeat`` composes of the
    takes loaded once, after one untimed (what the studio pays on every Compose)."""
    from kinesync.take import load_take

    takes = [load_take(spec, sc.up, sc.base_dir) for spec in sc.performers]
    kinesync.compose(sc, takes)         # warm: the first compose of a process imports more
    times = []
    for _ in range(max(1, repeat)):
        t = time.perf_counter()
        r = kinesync.compose(sc, takes)
        times.append(time.perf_counter() - t)
    return r, statistics.median(times)


def clearance_row(sc: kinesync.Scene, r: kinesync.Result, truth: np.ndarray, seconds: float
                  ) -> dict:
    """The second table's figures of one composition."""
    fs = r.metrics["foot_skate"]
    return {"slide": sum(v["added_slide_cm"] for v in fs.values()),
            "err": r.metrics["relative_error_cm"]["after_mean"],
            "before": r.metrics["relative_error_cm"]["before_mean"],
            "excess": excess_overlap(r, truth), "into": into_torso(sc, [
                (p.after.frame_times, p.after.displacement, p.after.yaw, p.after.shift)
                for p in r.performers]), "s": seconds}


def worker(scene: str, out: str, repeat: int) -> int:
    """``--worker``: compose ``scene`` (default preset) with whatever ``kinesync`` is on the
    path (another checkout's, ``--against``) and write its edits and figures to ``out``."""
    sc = kinesync.load_scene(Path(scene))
    r, seconds = timed_compose(sc, repeat)
    fs = r.metrics["foot_skate"]
    np.savez(out, **{f"{k}_{p.name}": getattr(p.after, k) for p in r.performers
                     for k in ("frame_times", "displacement", "yaw", "shift")})
    Path(out + ".json").write_text(json.dumps({
        "slide": sum(v["added_slide_cm"] for v in fs.values()),
        "err": r.metrics["relative_error_cm"]["after_mean"],
        "before": r.metrics["relative_error_cm"]["before_mean"],
        "distance_m": r.clearance["after"]["pairs"][f"{r.names[0]}|{r.names[1]}"],
        "s": seconds}))
    return 0


def against_row(scene: Path, sc: kinesync.Scene, truth: np.ndarray, src: str, repeat: int,
                tmp: Path) -> dict:
    """The second table's figures of the default preset as ``src`` composes it (its edits
    measured by this checkout, its own metrics)."""
    out = str(tmp / "against")
    subprocess.run([sys.executable, __file__, "--worker", str(scene), out, str(repeat)],
                   check=True, env=dict(os.environ, PYTHONPATH=str(Path(src).resolve())))
    got = json.loads(Path(out + ".json").read_text())
    z = np.load(out + ".npz")
    edits = [tuple(z[f"{k}_{spec.name}"] for k in ("frame_times", "displacement", "yaw",
                                                   "shift")) for spec in sc.performers]
    pair = got.pop("distance_m")
    fake = _Measured(sc, edits[0][0], pair)
    return {**got, "excess": excess_overlap(fake, truth), "into": into_torso(sc, edits)}


@dataclasses.dataclass
class _Measured:
    """What excess_overlap reads of a result composed elsewhere."""

    scene: kinesync.Scene
    a_times: np.ndarray
    pair: dict

    @property
    def names(self) -> tuple[str, ...]:
        return self.scene.names

    @property
    def clearance(self) -> dict:
        return {"after": {"pairs": {f"{self.names[0]}|{self.names[1]}": self.pair}}}

    @property
    def performers(self) -> list:
        return [type("P", (), {"after": type("E", (), {"frame_times": self.a_times})})]


def into_torso(sc: kinesync.Scene, edits: list[tuple]) -> dict:
    """The share of output instants where a body reaches more than 2 cm deeper into the
    partner's torso than in the together capture at the same instant (A's frame is the
    capture's frame; kinesync.method.clearance.pulled_clearance, a limb counting where
    wholly inside), and the deepest such excess (cm); ``edits`` (frame_times, displacement,
    yaw, shift) per performer."""
    from kinesync.compose import _bodies
    from kinesync.io.bvh import read_bvh
    from kinesync.joints import parent_indices
    from kinesync.method import clearance as cl
    from kinesync.take import load_take
    from kinesync.timeline import source_frames_at

    fps = sc.output_fps
    t = np.arange(int(max(e[0][-1] for e in edits) * fps) + 1) / fps
    comp = []
    for spec, (ft, disp, yaw, shift) in zip(sc.performers, edits, strict=True):
        take = load_take(spec, sc.up, sc.base_dir)
        comp.append(cl.at_times(_bodies(take, yaw, shift, disp, sc), ft, t))
    a = np.rint(source_frames_at(edits[0][0], t))
    ok = np.isfinite(a) & np.isfinite(comp[0].a[:, 0, 0]) & np.isfinite(comp[1].a[:, 0, 0])
    ai = a[ok].astype(int)
    ref = []
    for spec in sc.performers[:2]:
        tk = read_bvh(sc.reference[spec.name], metres_per_unit=spec.metres_per_unit)
        ref.append(cl.skeleton_bodies(tk.positions[ai], tk.node_names,
                                      parent_indices(tk.bvh.nodes), np.zeros(len(ai)),
                                      np.zeros((len(ai), 3)), sc.up, sc.clearance))
    got = [cl.Bodies(c.a[ok], c.b[ok], c.radius, c.torso, c.parts) for c in comp]

    def depth(x: cl.Bodies, y: cl.Bodies) -> np.ndarray:
        d, *_ = cl.pulled_clearance(x, y, 0.0)
        return np.where(np.isfinite(d) & (d < 0), -d, 0.0)

    ex = depth(*got) - depth(*ref)
    return {"share": float(np.mean(ex > 0.02)) if ex.size else 0.0,
            "worst_cm": float(max(0.0, ex.max()) * 100.0) if ex.size else 0.0}


def run_clearance(quick: bool, against: str | None, repeat: int) -> list[dict]:
    """The second table alone: the default preset without and with clearance (and as
    ``against`` composes it)."""
    rows = []
    with tempfile.TemporaryDirectory(prefix="kinesync-bench-") as tmp:
        for name, a, b, units, trim in pairs(quick):
            for diff in ("easy", "hard"):
                out = Path(tmp) / f"{name.replace('/', '-')}-{diff}"
                scene = simulate_separate(a, b, seed=SEEDS[diff], difficulty=diff,
                                          units=units, out_dir=out, a_frames=trim)
                sc = kinesync.load_scene(scene)
                off = dataclasses.replace(sc, path_params=dataclasses.replace(
                    sc.path_params, clearance=False))
                truth = truth_clearance(sc)
                row: dict = {"pair": name, "difficulty": diff}
                for key, s in (("off", off), ("on", sc)):
                    r, seconds = timed_compose(s, repeat)
                    row[key] = clearance_row(s, r, truth, seconds)
                if against:
                    row["old"] = against_row(scene, sc, truth, against, repeat, out)
                rows.append(row)
                print(f"  {name} {diff}", file=sys.stderr)
    return rows


def print_clearance(rows: list[dict]) -> None:
    cols = [c for c in ("off", "on", "old") if c in rows[0]]
    lab = " / ".join(cols)
    print(f"[path] clearance, default preset: {lab} ('old': --against, in this run). slide: "
          "foot slide the edit adds, cm (both performers); err: relative error after, cm; "
          "into: instants with a body > 2 cm deeper into the partner's torso than captured "
          "(a limb where wholly inside), %; any: any capsules > 2 cm deeper, %; torso: "
          "deepest torso excess, cm; ms: compose, takes loaded")

    def cell(r: dict, f) -> str:
        return " ".join(f"{f(r[c]):>6.2f}" for c in cols)

    w = 7 * len(cols) - 1
    head = f"{'pair':<12} {'diff':<5} | " + " | ".join(
        f"{h:^{w}}" for h in ("slide", "err", "into %", "any %", "torso cm", "ms"))
    print(head)
    print("-" * len(head))
    for r in rows:
        print(f"{r['pair']:<12} {r['difficulty']:<5} | {cell(r, lambda x: x['slide'])} | "
              f"{cell(r, lambda x: x['err'])} | "
              f"{cell(r, lambda x: x['into']['share'] * 100)} | "
              f"{cell(r, lambda x: x['excess']['any_share'] * 100)} | "
              f"{cell(r, lambda x: x['excess']['torso_worst_cm'])} | "
              f"{cell(r, lambda x: x['s'] * 1000)}")
    for c in cols:
        sl = np.array([r[c]["slide"] for r in rows])
        so = np.array([r["off"]["slide"] for r in rows])
        er = np.array([r[c]["err"] for r in rows])
        eo = np.array([r["off"]["err"] for r in rows])
        ms = np.array([r[c]["s"] for r in rows])
        mo = np.array([r["off"]["s"] for r in rows])
        into = np.mean([r[c]["into"]["share"] for r in rows]) * 100
        into_w = max(r[c]["into"]["worst_cm"] for r in rows)
        anys = np.mean([r[c]["excess"]["any_share"] for r in rows]) * 100
        torso_w = max(r[c]["excess"]["torso_worst_cm"] for r in rows)
        print(f"{c:>4}: slide {sl.sum():6.1f} cm ({sl.sum() / so.sum():.2f}x off, the most "
              f"added on a row {np.max(sl - so):+.2f} cm, rows above 1.15x: "
              f"{int(np.sum(sl > 1.15 * so + 1e-9))}); error {er.mean():.3f} cm "
              f"({er.mean() / eo.mean():.3f}x off, the most on a row {np.max(er / eo):.3f}x); "
              f"into {into:.2f} %, worst into {into_w:.1f} cm; any {anys:.2f} %; worst torso "
              f"{torso_w:.1f} cm; compose {np.median(ms / mo):.2f}x off (median over rows)")


def run(quick: bool) -> list[dict]:
    rows = []
    with tempfile.TemporaryDirectory(prefix="kinesync-bench-") as tmp:
        for name, a, b, units, trim in pairs(quick):
            for diff in ("easy", "hard"):
                seed = SEEDS[diff]
                t0 = time.perf_counter()
                out = Path(tmp) / f"{name.replace('/', '-')}-{diff}"
                scene = simulate_separate(a, b, seed=seed, difficulty=diff, units=units,
                                          out_dir=out, a_frames=trim)
                res = {}
                for preset in ("paper", "default", "oriented", "paper+hold", "vary",
                               "no clearance"):
                    sc = kinesync.load_scene(scene, preset="paper" if preset == "paper+hold"
                                             else preset if preset in ("paper", "default")
                                             else None)
                    if preset == "no clearance":  # the default without [path] clearance
                        sc = dataclasses.replace(sc, path_params=dataclasses.replace(
                            sc.path_params, clearance=False))
                    if preset == "vary":  # the default plus the slowly varying turn
                        sc = dataclasses.replace(sc, vary=True)
                    if preset == "paper+hold":  # the contact hold alone, on the paper
                        sc = dataclasses.replace(sc, path_params=dataclasses.replace(
                            sc.path_params, hold=DEFAULT_HOLD))
                    if preset == "oriented":  # the default's fitted turn alone, no hold
                        sc = dataclasses.replace(sc, path_params=dataclasses.replace(
                            sc.path_params, hold=0.0))
                    r = kinesync.compose(sc)
                    res[preset] = r.metrics
                sug = suggestion_error(scene)      # keyframe suggestions vs the truth
                e_p = res["paper"]["relative_error_cm"]
                e_d = res["default"]["relative_error_cm"]
                fs = res["default"]["foot_skate"]
                row = {"pair": name, "difficulty": diff, "seed": seed,
                       "keys": len(r.performers[0].take.keyframes),
                       "before": e_d["before_mean"], "paper": e_p["after_mean"],
                       "default": e_d["after_mean"],
                       "oriented": res["oriented"]["relative_error_cm"]["after_mean"],
                       "vary": res["vary"]["relative_error_cm"]["after_mean"],
                       "skate_before": skate_mean(fs, "before"),
                       "skate_after": skate_mean(fs, "after"),
                       "slide": sum(v["added_slide_cm"] for v in fs.values()),
                       "slide_paper": sum(v["added_slide_cm"]
                                          for v in res["paper"]["foot_skate"].values()),
                       "slide_hold": sum(v["added_slide_cm"]
                                         for v in res["paper+hold"]["foot_skate"].values()),
                       "err_hold": res["paper+hold"]["relative_error_cm"]["after_mean"],
                       "resid": res["default"]["relation_residual"]["after"]["max_position_cm"],
                       "acc_paper": res["paper"]["acceleration_change"]["B"]["rms_m_s2"],
                       "acc_default": res["default"]["acceleration_change"]["B"]["rms_m_s2"],
                       "sugg_ms": 0.5 * (sug["A"]["ms"] + sug["B"]["ms"]),
                       "even_ms": 0.5 * (sug["even"]["A"]["ms"] + sug["even"]["B"]["ms"]),
                       "s": time.perf_counter() - t0}
                rows.append(row)
                print(f"  {name} {diff} seed={seed}: {row['s']:.1f} s", file=sys.stderr)
    return rows


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--worker"]:
        return worker(argv[1], argv[2], int(argv[3]))
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="18/19 and one salsa take only")
    ap.add_argument("--clearance", action="store_true",
                    help="the clearance table alone (default preset with and without it)")
    ap.add_argument("--against", metavar="SRC",
                    help="also the default preset as another checkout's src/ composes it")
    ap.add_argument("--repeat", type=int, default=3, help="composes timed per row (median)")
    args = ap.parse_args(argv)
    if not DATA.is_dir():
        print(f"no data folder {DATA}", file=sys.stderr)
        return 2
    print(f"seeds: {SEEDS} (numpy default_rng); units: CMU {CMU_UNITS:.6f} m, salsa "
          f"{SALSA_UNITS} m per unit")
    clear = run_clearance(args.quick, args.against, args.repeat)
    if args.clearance:
        print_clearance(clear)
        return 0
    rows = run(args.quick)
    head = (f"{'pair':<12} {'diff':<5} {'seed':>4} {'keys':>4} | {'err before':>10} "
            f"{'after paper':>11} {'after default':>13} {'oriented':>8} | {'skate before':>12} "
            f"{'skate after':>11} {'slide paper':>11} {'+hold':>6} {'slide dflt':>10} | "
            f"{'kf resid':>8} | "
            f"{'acc B paper':>11} {'acc B dflt':>10} | {'sugg ms':>7} {'even ms':>7}")
    print("relative error: mean over segments, cm (eq. 15-17); skate: mean contact-foot "
          "speed, cm/s (default preset); slide: contact slide added by the edit, cm, both "
          "performers (paper / paper with the contact hold only / default); oriented: default "
          "with the contact hold off; "
          "kf resid: max keyframe position residual after (default), cm; sugg ms: median "
          "|true - nearest suggested keyframe| (kinesync suggest), mean of A and B, against "
          "as many evenly spaced frames (even ms); acc B: RMS change of B's root "
          "acceleration, m/s² (rate ramps and paths)")
    print(head)
    print("-" * len(head))
    for r in rows:
        print(f"{r['pair']:<12} {r['difficulty']:<5} {r['seed']:>4} {r['keys']:>4} | "
              f"{r['before']:>10.2f} {r['paper']:>11.2f} {r['default']:>13.2f} "
              f"{r['oriented']:>8.2f} | "
              f"{r['skate_before']:>12.2f} {r['skate_after']:>11.2f} {r['slide_paper']:>11.1f} "
              f"{r['slide_hold']:>6.1f} "
              f"{r['slide']:>10.1f} | "
              f"{r['resid']:>8.1e} | {r['acc_paper']:>11.3f} {r['acc_default']:>10.3f} | "
              f"{r['sugg_ms']:>7.0f} {r['even_ms']:>7.0f}")
    b = np.array([r["before"] for r in rows])
    p = np.array([r["paper"] for r in rows])
    d = np.array([r["default"] for r in rows])
    o = np.array([r["oriented"] for r in rows])
    v = np.array([r["vary"] for r in rows])
    print(f"mean after/before: paper {np.mean(p / b):.3f}, default {np.mean(d / b):.3f}, "
          f"oriented only {np.mean(o / b):.3f}, default + varying turn {np.mean(v / b):.3f}")
    sp = np.array([r["slide_paper"] for r in rows])
    sd = np.array([r["slide"] for r in rows])
    sh = np.array([r["slide_hold"] for r in rows])
    eh = np.array([r["err_hold"] for r in rows])
    print(f"added contact slide, sum over rows: paper {sp.sum():.1f} cm, paper + contact hold "
          f"{sh.sum():.1f} cm ({sh.sum() / sp.sum():.2f}x, error after/before "
          f"{np.mean(eh / b):.3f}), default {sd.sum():.1f} cm ({sd.sum() / sp.sum():.2f}x)")
    print_clearance(clear)
    return 0


if __name__ == "__main__":
    sys.exit(main())
