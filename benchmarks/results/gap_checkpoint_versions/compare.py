"""The fits two machines made of the same cases, side by side: iterations, training cost, parameters and
held-out window errors, for every fit both checkpoints hold.

    python benchmarks/results/gap_checkpoint_versions/compare.py DEVICE_ROOT HERE_ROOT [--seed 39] > compare.txt

Each root is a ``gap_cases.sh`` root (``ROOT/seed<k>/cases/<id>/diagnosis/fits_checkpoint.npz``).
"""
import argparse
from pathlib import Path

import numpy as np

from ddc import nn
from ddc.gap.checkpoint import CHECKPOINT_NAME, _unpack


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--seed", type=int, default=39)
    args = ap.parse_args()
    rel_theta, rel_err, same_iter = [], [], 0
    ca = Path(args.a) / f"seed{args.seed}" / "cases"
    for case in sorted(p.name for p in ca.iterdir()):
        pa = ca / case / "diagnosis" / CHECKPOINT_NAME
        pb = Path(args.b) / f"seed{args.seed}" / "cases" / case / "diagnosis" / CHECKPOINT_NAME
        if not (pa.exists() and pb.exists()):
            continue
        a, b = dict(nn.load(pa)), dict(nn.load(pb))
        common = sorted(set(a) & set(b))
        print(f"{case}: {len(a)} fits in A, {len(b)} in B, {len(common)} in both")
        for k in common:
            (fa, ea, *_), (fb, eb, *_) = _unpack(a[k]), _unpack(b[k])
            ta, tb = np.asarray(fa.theta), np.asarray(fb.theta)
            rt = float(np.max(np.abs(ta - tb) / np.maximum(np.abs(tb), 1e-12)))
            re = float(np.max(np.abs(np.asarray(ea) - np.asarray(eb)) / np.maximum(np.abs(np.asarray(eb)), 1e-300)))
            rel_theta.append(rt)
            rel_err.append(re)
            same_iter += fa.n_iter == fb.n_iter
            print(f"   {k:24s} iterations {fa.n_iter:2d}/{fb.n_iter:2d}  training cost {fa.cost:.7g}/{fb.cost:.7g}  "
                  f"theta max rel {rt:.1e}  held-out window errors max rel {re:.1e}")
    rt, re = np.array(rel_theta), np.array(rel_err)
    print(f"\n{len(rt)} fits in both; same iterations in {same_iter}; parameters: max rel difference {rt.max():.2e}, "
          f"median {np.median(rt):.2e}; held-out window errors: max {re.max():.2e}, median {np.median(re):.2e}")


if __name__ == "__main__":
    main()
