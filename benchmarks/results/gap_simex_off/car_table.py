"""The table of the car cases run both ways (car/<case>_<on|off>.json, written by car_ab.sh)."""
import glob
import json
import os

HERE = os.path.dirname(os.path.abspath(__file__))
lab = json.load(open(os.path.join(HERE, "../gap_benchmark_seed40_rc_car/labels.json")))
lab.update(json.load(open(os.path.join(HERE, "car/labels_rc_car-100.json"))))
print("| case | truth | SIMEX on | SIMEX off | on [s] | off [s] | off / on | single fits [s], on → off |")
print("| --- | --- | --- | --- | --- | --- | --- | --- |")
for f in sorted(glob.glob(os.path.join(HERE, "car/*_on.json"))):
    c = os.path.basename(f)[:-len("_on.json")]
    a, b = json.load(open(f)), json.load(open(f.replace("_on.json", "_off.json")))
    L = lab[c]
    if L["kind"] == "none":
        truth = "none"
    elif L["kind"] == "not_in_library":
        truth = f"{L['effects'][0]['name']} (not in library)"
    else:
        truth = "+".join(e["name"] for e in L["effects"])

    def ans(x):
        return x["best"] if x["verdict"] == "explained" else x["verdict"]
    print(f"| {c} | {truth} | {ans(a)} | {ans(b)} | {a['wall_s']:.0f} | {b['wall_s']:.0f} | "
          f"{b['wall_s'] / a['wall_s']:.3f} | {a['timing']['fit_singles_s']:.0f} → {b['timing']['fit_singles_s']:.0f} |")
