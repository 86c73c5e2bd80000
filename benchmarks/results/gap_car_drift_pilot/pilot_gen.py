"""Fit-free pilot: the car's detectability under excitation 'car' vs 'car_drift', paired seeds."""
import dataclasses, json, sys
from pathlib import Path
import numpy as np
from ddc.gap import benchmark as B
exc, seeds, root = sys.argv[1], [int(s) for s in sys.argv[2].split(",")], Path(sys.argv[3])
B.SYSTEMS["rc_car"] = dataclasses.replace(B.SYSTEMS["rc_car"], excitation=exc)
for s in seeds:
    out = root / f"{exc}_{s}"
    labels = {}
    for spec in B.plan(["rc_car"], 20, s):
        g = B.generate_case(spec, out)
        labels[spec.case_id] = g.labels
    json.dump(labels, open(out / "labels.json", "w"), default=str)
    print(s, "done", flush=True)
