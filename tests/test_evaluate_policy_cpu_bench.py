"""benchmarks/evaluate_policy_cpu.py: the pieces that do not refine (the refines are the CLI's and the benchmarks')."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import evaluate_policy_cpu as ev  # noqa: E402


def test_sanitize_replaces_the_specific_path_first():
    text = '{"a": "/w/x/held/clips/c.npz", "b": "/w/x/out.npz", "c": "/data/mdm_dance"}'
    got = ev.sanitize(text, [("/w/x/held", "HELD"), ("/w/x", "OUT"), ("/data", "data")])
    assert got == '{"a": "HELD/clips/c.npz", "b": "OUT/out.npz", "c": "data/mdm_dance"}'
    # the order given does not matter, and a path is replaced only as a whole part
    assert ev.sanitize(text, [("/w/x", "OUT"), ("/data", "data"), ("/w/x/held", "HELD")]) == got
    assert ev.sanitize('"/w/xy/a" "/w/x=1"', [("/w/x", "OUT"), ("/", "ROOT")]) == '"/w/xy/a" "OUT=1"'


def test_placements_mean_counts_the_set_as_given_once():
    first = {"accepted_per_repeat": [7, 5, 7, 7, 8]}
    second = {"accepted_per_repeat": [7, 6, 6, 8, 8, 8]}
    assert ev.placements_mean([first, second]) == 7.0
    assert ev.placements_mean([first]) == 34 / 5


def test_set_summary_reads_a_refine_report():
    report = {"summary": {"accepted": 3, "clips": 4, "mpjpe_mm_accepted": 50.0,
                          "refined_accepted": {"penetrate_mm": 0.4, "float_mm": 0.1, "skate_mm": 9.0, "pfc": 1.0}},
              "timings": {"total_s": 12.5}}
    assert ev.set_summary(report) == {"accepted": 3, "clips": 4, "mpjpe_mm": 50.0, "penetrate_mm": 0.4,
                                      "float_mm": 0.1, "skate_mm": 9.0, "seconds": 12.5}
