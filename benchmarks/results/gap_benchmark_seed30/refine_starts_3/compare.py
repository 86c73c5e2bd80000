"""Pair two scored roots of one seed case by case (results.json of benchmarks.gap_benchmark --score-only)."""
import json, statistics, sys
a, b, la, lb = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4]
A = {c["case"]: c for c in json.load(open(f"{a}/results.json"))["cases"]}
B = {c["case"]: c for c in json.load(open(f"{b}/results.json"))["cases"]}
assert A.keys() == B.keys(), "different cases"
def summ(R):
    s = [c for c in R.values() if c["kind"] == "single"]
    fa = {k: [c for c in R.values() if c["kind"] == k] for k in ("none", "not_in_library")}
    return {"single_right": sum(c["predicted"] == c["truth"] for c in s), "single_n": len(s),
            "fa_none": sum(c["verdict"] == "explained" for c in fa["none"]),
            "fa_nil": sum(c["verdict"] == "explained" for c in fa["not_in_library"]),
            "n_none": len(fa["none"]), "n_nil": len(fa["not_in_library"]),
            "median_wall_s": statistics.median(c["wall_s"] for c in R.values()),
            "total_wall_s": sum(c["wall_s"] for c in R.values())}
sa, sb = summ(A), summ(B)
print(f"# {la} against {lb}\n")
print(f"| | {la} | {lb} |\n| --- | --- | --- |")
for k in sa:
    print(f"| {k} | {sa[k]:.1f} | {sb[k]:.1f} |" if isinstance(sa[k], float) else f"| {k} | {sa[k]} | {sb[k]} |")
print(f"\nwall-time ratio of the medians ({lb} / {la}): {sb['median_wall_s'] / sa['median_wall_s']:.3f}\n")
print("Changed answers:\n")
n = 0
for k in sorted(A):
    if A[k]["predicted"] != B[k]["predicted"]:
        n += 1
        print(f"- {k} ({A[k]['kind']}, truth {A[k]['truth']}): {A[k]['predicted']} -> {B[k]['predicted']}")
if not n:
    print("- none")
json.dump({"a": sa, "b": sb}, open(f"{b}/../pair_summary.json", "w"), indent=1)
