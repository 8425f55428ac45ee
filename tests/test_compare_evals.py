"""scripts/compare_evals.py: the figure-by-figure count BENCHMARKS.md reports (leads / ties / trails
at two decimals), on hand-written `eval --json` files whose answer is known."""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

_SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "compare_evals.py"
_spec = importlib.util.spec_from_file_location("compare_evals", _SCRIPT)
ce = importlib.util.module_from_spec(_spec)
sys.modules["compare_evals"] = ce
_spec.loader.exec_module(ce)


def _entry(name, r, a, e, success=1.0, settle=30.0):
    return {"scenario": name, "episodes": 4, "success_rate": success, "range_rms_m": r, "azimuth_rms_deg": a,
            "elevation_rms_deg": e, "settling_time_s": settle}


def _write(path, *entries):
    path.write_text(json.dumps({"scenarios": list(entries), "overall": {}}))
    return str(path)


def test_counts_at_two_decimals_over_split_files(tmp_path):
    law_a = _write(tmp_path / "law_a.json", _entry("circle", 0.394, 0.250, 0.050))
    law_b = _write(tmp_path / "law_b.json", _entry("figure8", 7.59, 15.99, 1.63), _entry("only_law", 1, 1, 1))
    ours = _write(tmp_path / "ours.json",
                  # 0.394 vs 0.391 round to 0.39 both: a tie; 0.246 -> 0.25 ties 0.250; 0.041 leads 0.050
                  _entry("circle", 0.391, 0.246, 0.041),
                  # 7.60 trails 7.59; 15.90 leads; 1.63 ties
                  _entry("figure8", 7.60, 15.90, 1.63))
    results = {"law": ce.load_results([Path(law_a), Path(law_b)]), "ours": ce.load_results([Path(ours)])}
    cmp = ce.compare(results, "law", list(ce.RMS_METRICS), 2)
    assert cmp["scenarios"] == ["circle", "figure8"]  # only_law is not in ours: not compared
    got = cmp["against_reference"]["ours"]
    assert got["counts"] == {"lead": 2, "tie": 3, "trail": 1}
    assert got["figures"]["circle"]["elevation_rms_deg"] == {"verdict": "lead", "ratio": 0.041 / 0.050}
    assert got["figures"]["figure8"]["range_rms_m"]["verdict"] == "trail"
    # at three decimals the circle's range is no longer a tie
    assert ce.compare(results, "law", ["range_rms_m"], 3)["against_reference"]["ours"]["counts"] == {
        "lead": 1, "tie": 0, "trail": 1}


def test_success_counts_upwards_and_nulls_are_skipped(tmp_path):
    ref = {"s": _entry("s", 1, 1, 1, success=0.5, settle=None)}
    other = {"s": _entry("s", 1, 1, 1, success=0.9, settle=20.0)}
    cmp = ce.compare({"ref": ref, "other": other}, "ref", ["success_rate", "settling_time_s"], 2)
    assert cmp["against_reference"]["other"]["counts"] == {"lead": 1, "tie": 0, "trail": 0}
    assert ce.verdict(0.0, 0.0, 2, "range_rms_m") == "tie"


def test_cli_prints_the_table_and_bad_input_is_one_line_exit_2(tmp_path):
    a = _write(tmp_path / "a.json", _entry("circle", 0.40, 0.25, 0.05))
    b = _write(tmp_path / "b.json", _entry("circle", 0.30, 0.25, 0.06))
    ok = subprocess.run([sys.executable, str(_SCRIPT), f"law={a}", f"ours={b}"], capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    assert "| circle | 0.40 / 0.30 m | 0.25 / 0.25 ° | 0.05 / 0.06 ° |" in ok.stdout
    assert "ours against law at 2 decimals: leads on 1 of 3, ties 1, trails on 1" in ok.stdout
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    for args in ([f"law={bad}"], ["law"], [f"law={a}", f"law={b}"], [f"law={a}", "--ref", "nobody"]):
        proc = subprocess.run([sys.executable, str(_SCRIPT), *args], capture_output=True, text=True)
        assert proc.returncode == 2, (args, proc.stderr)
        assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr


def test_a_dotted_metric_reaches_a_nested_figure_and_a_missing_one_is_not_counted(tmp_path):
    old = _entry("s", 1, 1, 1)  # an eval from before post_settle existed
    new = dict(_entry("s", 1, 1, 1), post_settle={"range_rms_m": 2.345})
    assert ce.figure(new, "post_settle.range_rms_m") == 2.345
    assert ce.figure(old, "post_settle.range_rms_m") is None
    assert ce.figure(new, "post_settle.range_rms_m.deeper") is None
    cmp = ce.compare({"a": {"s": new}, "b": {"s": dict(new, post_settle={"range_rms_m": 2.0})}, "c": {"s": old}},
                     "a", ["post_settle.range_rms_m"], 2)
    assert cmp["against_reference"]["b"]["counts"] == {"lead": 1, "tie": 0, "trail": 0}
    assert cmp["against_reference"]["c"]["counts"] == {"lead": 0, "tie": 0, "trail": 0}


def test_closest_approach_counts_upwards_and_non_finite_figures_are_skipped():
    ref = {"s": dict(_entry("s", 1, 1, 1), closest_approach_m=20.0)}
    nearer = {"s": dict(_entry("s", float("nan"), 1, 1), closest_approach_m=5.0)}
    cmp = ce.compare({"ref": ref, "nearer": nearer}, "ref", ["closest_approach_m", "range_rms_m"], 2)
    assert cmp["against_reference"]["nearer"]["counts"] == {"lead": 0, "tie": 0, "trail": 1}


def test_cli_rejects_a_metric_no_result_has_and_negative_decimals(tmp_path):
    a = _write(tmp_path / "a.json", _entry("circle", 0.40, 0.25, 0.05))
    for extra in (["--metric", "range_rms"], ["--decimals", "-1"]):
        proc = subprocess.run([sys.executable, str(_SCRIPT), f"law={a}", f"ours={a}", *extra],
                              capture_output=True, text=True)
        assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, (extra, proc.stderr)
