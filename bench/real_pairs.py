"""Benchmark on every together-captured pair in ../shared/data (protocol: data/README.md).

For each pair and difficulty (easy, hard) a separate capture of B is simulated with a fixed,
printed seed (kinesync.tools.benchmark.simulate_separate, scene files in a temporary folder), then
composed with ``--preset paper`` and with the default preset (also without its ``[path]
clearance``). One table: relative error
(eq. 15-17, mean over segments, cm) before and after, and the mean horizontal speed of
contact feet (cm/s, kinesync.metrics.foot_skate, mean over both performers' contact steps)
before and after, all measured in this run; a second table: the overlap of bodies beyond
the together capture's (kinesync.method.clearance capsules), the error and the added slide,
without and with ``[path] clearance``.

    PYTHONPATH=src python bench/real_pairs.py [--quick]
"""

from __future__ import annotations

import argparse
import dataclasses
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
                    if preset in ("default", "no clearance"):
                        truth = truth_clearance(sc)
                        res[preset] = {**r.metrics, "excess": excess_overlap(r, truth)}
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
                       "err_noclr": res["no clearance"]["relative_error_cm"]["after_mean"],
                       "slide_noclr": sum(v["added_slide_cm"] for v in
                                          res["no clearance"]["foot_skate"].values()),
                       "ex_noclr": res["no clearance"]["excess"],
                       "ex": res["default"]["excess"],
                       "s": time.perf_counter() - t0}
                rows.append(row)
                print(f"  {name} {diff} seed={seed}: {row['s']:.1f} s", file=sys.stderr)
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="18/19 and one salsa take only")
    args = ap.parse_args(argv)
    if not DATA.is_dir():
        print(f"no data folder {DATA}", file=sys.stderr)
        return 2
    print(f"seeds: {SEEDS} (numpy default_rng); units: CMU {CMU_UNITS:.6f} m, salsa "
          f"{SALSA_UNITS} m per unit")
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
    print("clearance (method/clearance.py): overlap beyond the together capture at the same "
          "instant, default preset without / with [path] clearance: share of output instants "
          "with the bodies (any capsules) or the torsos > 2 cm deeper than captured (%), the "
          "deepest torso excess (cm); error after/before and added slide (cm) without / with")
    head2 = (f"{'pair':<12} {'diff':<5} | {'any % off':>9} {'on':>6} | {'torso % off':>11} "
             f"{'on':>6} | {'worst cm off':>12} {'on':>6} | {'err/bef off':>11} {'on':>6} | "
             f"{'slide off':>9} {'on':>6}")
    print(head2)
    print("-" * len(head2))
    for r in rows:
        x0, x1 = r["ex_noclr"], r["ex"]
        print(f"{r['pair']:<12} {r['difficulty']:<5} | {x0['any_share'] * 100:>9.2f} "
              f"{x1['any_share'] * 100:>6.2f} | {x0['torso_share'] * 100:>11.2f} "
              f"{x1['torso_share'] * 100:>6.2f} | {x0['torso_worst_cm']:>12.1f} "
              f"{x1['torso_worst_cm']:>6.1f} | {r['err_noclr'] / r['before']:>11.3f} "
              f"{r['default'] / r['before']:>6.3f} | {r['slide_noclr']:>9.1f} {r['slide']:>6.1f}")
    en = np.array([r["err_noclr"] for r in rows])
    print(f"mean: any {np.mean([r['ex_noclr']['any_share'] for r in rows]) * 100:.2f} -> "
          f"{np.mean([r['ex']['any_share'] for r in rows]) * 100:.2f} %, torso "
          f"{np.mean([r['ex_noclr']['torso_share'] for r in rows]) * 100:.2f} -> "
          f"{np.mean([r['ex']['torso_share'] for r in rows]) * 100:.2f} %, worst torso "
          f"{max(r['ex_noclr']['torso_worst_cm'] for r in rows):.1f} -> "
          f"{max(r['ex']['torso_worst_cm'] for r in rows):.1f} cm; error after/before "
          f"{np.mean(en / b):.3f} -> {np.mean(d / b):.3f}; added slide "
          f"{sum(r['slide_noclr'] for r in rows):.1f} -> {sd.sum():.1f} cm")
    return 0


if __name__ == "__main__":
    sys.exit(main())
