"""Case-by-case comparison of two runs of the same seed (SIMEX on / off): answers that differ,
and the pooled metrics. Usage: python compare.py ON_SEED_DIR OFF_SEED_DIR [ON OFF ...]"""
import json
import sys

import numpy as np


def load(d):
    r = json.load(open(f"{d}/results.json"))
    return r, {c["case"]: c for c in r["cases"]}


def main(pairs):
    tot = {k: {"single": 0, "n_single": 0, "fa_none": 0, "n_none": 0, "fa_nil": 0, "n_nil": 0, "perr": [],
               "walls": {}} for k in ("on", "off")}
    for on_dir, off_dir in pairs:
        runs = {"on": load(on_dir), "off": load(off_dir)}
        for k, (r, cs) in runs.items():
            t = tot[k]
            t["walls"].update({c["case"]: c["wall_s"] for c in cs.values() if not c.get("error")})
            # the scorer's own counts (rates x n)
            t["n_single"] += r["single"]["n"]
            t["single"] += int(round(r["single"]["top1"] * r["single"]["n"]))
            for key, kind in (("none", "none"), ("nil", "not_in_library")):
                fa = r["false_attribution"][kind]
                t[f"n_{key}"] += fa["n"]
                t[f"fa_{key}"] += int(round(fa["rate"] * fa["n"]))
            t["perr"] += [x["rel_err"] for x in r["param_rel_error"]["cases"]]
        on, off = runs["on"][1], runs["off"][1]
        for cid in sorted(on):
            a, b = on[cid], off.get(cid)
            if b is None:
                print(f"{cid}: missing off")
                continue
            if a["predicted"] != b["predicted"]:
                print(f"{cid} ({a['kind']}, truth {a['truth']}): on {a['predicted']} ({a.get('chosen_shrink')}) -> "
                      f"off {b['predicted']} ({b.get('chosen_shrink')})")
    for k, t in tot.items():
        print(f"{k:3s}: single top-1 {t['single']}/{t['n_single']}, FA none {t['fa_none']}/{t['n_none']}, "
              f"FA not-in-library {t['fa_nil']}/{t['n_nil']}, median parameter error {np.median(t['perr']):.4f} "
              f"(n={len(t['perr'])}), median wall per case {np.median(list(t['walls'].values())):.1f} s")
    common = sorted(set(tot["on"]["walls"]) & set(tot["off"]["walls"]))
    ratio = [tot["off"]["walls"][c] / tot["on"]["walls"][c] for c in common]
    print(f"wall off/on per case: median {np.median(ratio):.3f} over {len(common)} cases")


if __name__ == "__main__":
    a = sys.argv[1:]
    main(list(zip(a[0::2], a[1::2])))
