"""Run from the repository root: python benchmarks/results/gap_adequacy_fallback_scan/redecide_scan.py.
Redecide, with adequacy_fallback off and on, every stored diagnosis where it could act: some
fitted candidate leaves at most adequacy_ratio (5) noise floors and one that scores higher leaves
more (the residual ratios and scores as written). Lists the answers that change."""
import glob, json, os, tarfile, tempfile
from ddc.gap.diagnose import redecide

root = "benchmarks/results"
n_read = n_cand = 0
changes = []
for tgz in sorted(glob.glob(f"{root}/{os.environ.get('FOLDERS', 'gap_benchmark*')}/diagnoses*.tgz")):
    folder = tgz.split("/")[2]
    lp = os.path.join(os.path.dirname(tgz), "labels.json")
    labels = json.load(open(lp)) if os.path.exists(lp) else {}
    with tempfile.TemporaryDirectory() as td:
        with tarfile.open(tgz) as t:
            t.extractall(td, filter="data")
        for dj in sorted(glob.glob(f"{td}/**/diagnosis.json", recursive=True)):
            d = os.path.dirname(dj)
            if not os.path.exists(os.path.join(d, "heldout_errors.npz")):
                continue
            n_read += 1
            data = json.load(open(dj))
            fit = [r for r in data["ranking"] if r.get("status") == "fitted" and r.get("residual_ratio") is not None
                   and r.get("score") is not None]
            if not any(a["residual_ratio"] <= 5 and any(b["score"] > a["score"] and b["residual_ratio"] > 5 for b in fit)
                       for a in fit):
                continue
            n_cand += 1
            case = d.split("/")[-2]
            try:
                a, b = redecide(d), redecide(d, adequacy_fallback=True)
            except Exception as e:
                print("skip", folder, case, type(e).__name__, str(e)[:80], flush=True)
                continue
            if a["best_effect"] != b["best_effect"]:
                lab = labels.get(case, {})
                truth = [e["name"] for e in lab.get("effects", [])] if isinstance(lab, dict) else lab
                changes.append((folder, case, lab.get("kind") if isinstance(lab, dict) else None, truth,
                                a["best_effect"], b["best_effect"], b["decision"]["adequacy_fallback"]["effect"]))
                print(changes[-1], flush=True)
print(f"{n_read} stored diagnoses read; {n_cand} where the fallback could act were redecided; "
      f"{len(changes)} answers change", flush=True)
