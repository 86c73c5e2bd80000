"""Side-by-side table of the fits of two diagnoses of one log (the code before and after a change that
should only remove work): per effect, wall time, finite-difference columns, iterations, training cost,
held-out shrink and the largest parameter difference. Usage: python compare.py BEFORE_DIR AFTER_DIR [...]"""
import json
import sys
from pathlib import Path


def load(d):
    return {r["effect"]: r for r in json.loads((Path(d) / "diagnosis.json").read_text())["ranking"]}


def main(pairs):
    print("| effect | fit time before → after [s] | ratio | finite-difference columns | iterations | "
          "training cost before / after | shrink before / after | params compared | largest |Δ| |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for before, after in pairs:
        b, a = load(before), load(after)
        for e in b:
            fb, fa = b[e]["fit"], a[e]["fit"]
            common = sorted(set(b[e]["params"]) & set(a[e]["params"]))
            dmax = max((abs(b[e]["params"][k] - a[e]["params"][k]) for k in common), default=float("nan"))
            print(f"| {e} | {fb['time_s']:.1f} → {fa['time_s']:.1f} | {fa['time_s'] / fb['time_s']:.2f} | "
                  f"{fb['zero_order_columns']} → {fa['zero_order_columns']} | {fb['iterations']} → {fa['iterations']} | "
                  f"{fb['train_cost']:.6g} / {fa['train_cost']:.6g} | {b[e]['shrink']:.4f} / {a[e]['shrink']:.4f} | "
                  f"{len(common)} of {len(b[e]['params'])} → {len(a[e]['params'])} | {dmax:.3g} |")


if __name__ == "__main__":
    args = sys.argv[1:]
    main(list(zip(args[::2], args[1::2])))
