"""How close ``kinesync suggest`` falls to the true interaction moments (real pairs).

For each together-captured pair of ../shared/data (CMU 18_01/19_01 without the T-pose frame
0, the 7 salsa takes 60/61) a separate capture of B is simulated with
:func:`kinesync.tools.benchmark.simulate_separate` (same seed as bench/real_pairs.py, easy), then
:func:`kinesync.tools.suggest.suggest` runs on the generated scene, which sees A.bvh and the warped
B.bvh only. The true keyframes are the ones simulate_separate wrote (interaction moments of
the together capture, benchmark.json; B's mapped through the known warp). For each true
keyframe (frame 0 left out) the nearest suggested frame of the same performer is found; the
table gives the median absolute error in frames and ms for A and for B (B in its own, warped
frames), and the same for an evenly spaced baseline with as many keyframes.

    PYTHONPATH=src python bench/suggest_eval.py [--quick]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

from kinesync.tools.benchmark import simulate_separate
from kinesync.tools.suggest import suggestion_error

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "bench"))
from real_pairs import DATA, SEEDS, pairs  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="18/19 and salsa take 01 only")
    ap.add_argument("--max", type=int, default=12, help="most suggested keyframes")
    args = ap.parse_args(argv)
    if not DATA.is_dir():
        print(f"no data folder {DATA}", file=sys.stderr)
        return 2
    seed = SEEDS["easy"]
    print(f"seed {seed} (easy, as bench/real_pairs.py); error = median over true keyframes "
          "of |true - nearest suggested| (frame 0 left out); B in its warped frames; "
          "even = as many evenly spaced frames")
    head = (f"{'pair':<12} {'fps':>4} {'true':>4} {'sugg':>4} | {'A frames':>8} {'A ms':>6} "
            f"{'B frames':>8} {'B ms':>6} | {'even A ms':>9} {'even B ms':>9}")
    print(head)
    print("-" * len(head))
    rows = []
    with tempfile.TemporaryDirectory(prefix="kinesync-suggest-") as tmp:
        for name, a, b, units, trim in pairs(args.quick):
            out = Path(tmp) / name.replace("/", "-")
            scene = simulate_separate(a, b, seed=seed, difficulty="easy", units=units,
                                      out_dir=out, a_frames=trim)
            r = suggestion_error(scene, n_max=args.max)
            rows.append(r)
            print(f"{name:<12} {r['fps']:>4.0f} {r['n_true']:>4} {r['n_suggested']:>4} | "
                  f"{r['A']['frames']:>8.1f} {r['A']['ms']:>6.0f} {r['B']['frames']:>8.1f} "
                  f"{r['B']['ms']:>6.0f} | {r['even']['A']['ms']:>9.0f} "
                  f"{r['even']['B']['ms']:>9.0f}")
    ms = np.array([[r["A"]["ms"], r["B"]["ms"], r["even"]["A"]["ms"], r["even"]["B"]["ms"]]
                   for r in rows])
    med = np.median(ms, axis=0)
    print(f"{'median':<12} {'':>4} {'':>4} {'':>4} | {'':>8} {med[0]:>6.0f} {'':>8} "
          f"{med[1]:>6.0f} | {med[2]:>9.0f} {med[3]:>9.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
