"""experiments.gap_real: per-diagnosis summaries merge into one results file (separate processes)."""
import json

import pytest


def test_report_merges_the_summaries_present(tmp_path):
    from experiments import gap_real as G

    s1 = {"verdict": "explained", "ranking": [{"effect": "joint_coulomb_friction", "shrink": 0.5}], "wall_s": 3.0,
          "fitted_coulomb": 0.02}
    s2 = {"verdict": "none", "ranking": [], "wall_s": 1.0}
    for name, s in (("bam_kp100", s1), ("multiarm_freeswing", s2)):
        (tmp_path / name).mkdir()
        (tmp_path / name / "summary.json").write_text(json.dumps(s))
    res = G.report(tmp_path)
    assert set(res["bam"]) == {"kp100"} and set(res["multiarm"]) == {"freeswing"}
    md = (tmp_path / "results.md").read_text()
    assert "| kp100 | explained | joint_coulomb_friction (50%) | 0.02 |" in md and "| freeswing | none |" in md
    assert json.loads((tmp_path / "results.json").read_text())["bam"]["kp100"]["fitted_coulomb"] == 0.02
    with pytest.raises(ValueError, match="unknown diagnosis name"):
        G.run(tmp_path, only=["bam_kp999"])
    # the short free swing is diagnosed with windows short enough for the significance test
    fs = [it for it in G._items(False) if it[0] == "multiarm_freeswing"][0]
    assert fs[5] == {"window_s": G.FREESWING_WINDOW_S} and G.FREESWING_WINDOW_S < 0.3
