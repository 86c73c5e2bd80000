"""The ``ddc`` command: subcommands that forward their arguments get every one of them, in order."""
import pytest

import ddc.demo
import ddc.gap.benchmark
from ddc import cli
from ddc.gap import cli as gap_cli


@pytest.fixture
def captured(monkeypatch):
    got = {}

    def fake(name):
        def main(argv):
            got[name] = list(argv)
            return 0
        return main

    monkeypatch.setattr(ddc.demo, "main", fake("demo"))
    monkeypatch.setattr(ddc.gap.benchmark, "main", fake("benchmark"))
    return got


@pytest.mark.parametrize("argv", [[], ["--out", "X", "--no-progress", "--seed", "3"], ["--quick"],
                                  ["--effects", "body_mass,armature", "--excite-s", "8"], ["--help"]])
def test_demo_gets_all_its_arguments(captured, argv):
    assert cli.main(["demo", *argv]) == 0
    assert captured["demo"] == argv


@pytest.mark.parametrize("main,prefix", [(cli.main, ["gap", "benchmark"]), (gap_cli.main, ["benchmark"])])
def test_gap_benchmark_gets_all_its_arguments(captured, main, prefix):
    argv = ["--systems", "pendulum,arm", "--seed", "3", "--out", "R", "--score-only", "--no-progress"]
    assert main([*prefix, *argv]) == 0
    assert captured["benchmark"] == argv


def test_other_subcommands_still_reject_unknown_options(captured, capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["reproduce", "--only", "x", "--bogus"])
    assert e.value.code == 2 and "unrecognized arguments: --bogus" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        gap_cli.main(["diagnose", "--model", "m.xml", "--log", "a.npz", "--out", "o", "--bogus"])
    assert not captured
