"""bench/report.py: a section rendered from a hand-made dict, and marker replacement that leaves the
text outside the markers byte-identical; bench/speedup.py's table and the machine stamp (no
benchmark runs, no Taichi)."""
import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # bench/ is imported from the repository root, as the scripts do
    sys.path.insert(0, str(ROOT))

from bench import report  # noqa: E402

THROUGHPUT = {"machine": "test box, 2 cores", "date": "2030-01-02",
              "walls": [{"elements": 2048, "bonds": 12257, "build_s": 0.546, "step_s": 0.0038012,
                         "element_steps_per_s": 538782.05, "dt_s": 2.5e-5, "real_time_factor": 0.006574}]}


def test_throughput_section_text():
    text = report.render_section("throughput", THROUGHPUT, "bench/results/throughput.json", "2030-01-02")
    assert text == (
        "Machine: test box, 2 cores; date: 2030-01-02 (`bench/results/throughput.json`, written into this block by "
        "`python bench/report.py`).\n"
        "\n"
        "| elements | bonds | per step | element-steps / s | x real time | build |\n"
        "|---|---|---|---|---|---|\n"
        "| 2,048 | 12,257 | 3.80 ms | 538,782 | 0.0066 | 0.5 s |")


def test_skipping_section_groups_rows_by_scene_and_allows_null_real_time():
    data = {"machine": "m", "quick": True, "scenes": [
        {"name": "big wall", "elements": 3000, "bonds": 17000, "simulated_s": 0.0025, "rows": [
            {"variant": "all on", "step_s": 0.002, "speedup_vs_nothing_skipped": 2.5, "grid_builds": 3,
             "mean_awake_fraction": 0.4, "bonds_broken_fraction": 0.01234, "largest_fragment_fraction": 0.9876,
             "real_time_factor": None},
            {"variant": "nothing skipped", "step_s": 0.005, "speedup_vs_nothing_skipped": 1.0, "grid_builds": 100,
             "mean_awake_fraction": 1.0, "bonds_broken_fraction": 0.0125, "largest_fragment_fraction": 0.98,
             "real_time_factor": 0.005}]}]}
    lines = report.render_section("skipping", data, "s.json", "d").splitlines()
    assert "--quick smoke run" in lines[0]
    assert lines[4] == ("| big wall (3,000 elements, 17,000 bonds, 0.0025 s simulated) | all on | 2.000 ms | 2.50 x "
                        "| 3 | 0.40 | 0.0123 | 0.988 | - |")
    assert lines[5] == "|  | nothing skipped | 5.000 ms | 1.00 x | 100 | 1.00 | 0.0125 | 0.980 | 0.0050 |"


def test_markers_replaced_and_outside_text_byte_identical(tmp_path):
    before = "# Title\r\n\r\nprose  with trailing spaces  \r\n<!-- bench:throughput -->\r\n"
    middle = "old hand-written table\r\n"
    after = "<!-- /bench:throughput -->\r\nmore prose, ünïcode\r\n<!-- bench:skipping -->\r\nkept\r\n"
    doc = tmp_path / "B.md"
    doc.write_bytes((before + middle + after).encode("utf-8"))
    results = tmp_path / "results"
    results.mkdir()
    (results / "throughput.json").write_text(json.dumps(THROUGHPUT))

    assert report.main(["--check", "--results", str(results), "--doc", str(doc)]) == 1
    assert doc.read_bytes() == (before + middle + after).encode("utf-8")  # --check writes nothing
    assert report.main(["--results", str(results), "--doc", str(doc)]) == 0
    new = doc.read_bytes().decode("utf-8")
    assert new.startswith(before) and new.endswith(after)
    inner = new[len(before):len(new) - len(after)]
    assert "| 2,048 | 12,257 | 3.80 ms | 538,782 | 0.0066 | 0.5 s |\r\n" in inner
    assert "old hand-written" not in inner and "\r\n" in inner and "\n" not in inner.replace("\r\n", "")
    assert report.main(["--check", "--results", str(results), "--doc", str(doc)]) == 0  # now up to date


def test_missing_or_broken_markers_leave_text_alone():
    text = "a\n<!-- bench:stability -->\nx\n<!-- bench:stability -->\n"
    new, warnings = report.replace_blocks(text, {"stability": "T", "throughput": "U"})
    assert new == text
    assert len(warnings) == 2 and all("not written" in w for w in warnings)


def test_machine_names_the_cpu_and_its_core_generation():
    """Results name the CPU they ran on: this machine's "AMD EPYC" has been Zen 2 and Zen 3 on
    different days, ~1.5x apart in speed."""
    from bench.results_io import cpu_model
    amd = "processor : 0\nvendor_id : AuthenticAMD\ncpu family : {f}\nmodel : {m}\nmodel name : AMD EPYC\n"
    assert cpu_model(amd.format(f=23, m=49)) == "AMD EPYC, family 23 model 49 (Zen 2)"
    assert cpu_model(amd.format(f=25, m=1)) == "AMD EPYC, family 25 model 1 (Zen 3)"
    assert cpu_model(amd.format(f=25, m=17)) == "AMD EPYC, family 25 model 17 (Zen 4)"
    intel = "vendor_id : GenuineIntel\ncpu family : 6\nmodel : 85\nmodel name : Intel(R) Xeon(R)\n"
    assert cpu_model(intel) == "Intel(R) Xeon(R), family 6 model 85"
    assert cpu_model("model name : Some CPU\n") == "Some CPU"  # no family / model lines (ARM)


def test_speedup_table_gives_each_rounds_ratio_beside_best_against_best():
    from bench import speedup
    before = [{"sim_s_per_wall_s": 0.01}, {"sim_s_per_wall_s": 0.02}]
    after = [{"sim_s_per_wall_s": 0.09}, {"sim_s_per_wall_s": 0.10}]
    assert speedup.round_speedups(before, after) == pytest.approx([9.0, 5.0])
    row = {"dt_s": 4e-5, "step_wall_s": 10.0, "settle_s": 1.0, "process_s": 12.0, "sim_s_per_wall_s": 0.10,
           "bonds_broken_fraction": 0.2, "fragments": 3, "largest_fragment_mass_fraction": 0.9, "shape_iou": None}
    text = speedup.table([dict(row, scene="s", version="before", speedup=1.0),
                          dict(row, scene="s", version="after", speedup=5.0, round_speedups=[9.0, 5.0])], "abc")
    lines = text.splitlines()
    assert "x per round" in lines[0] and len(lines) == 4
    assert "| 5.00 | 9.00 / 5.00 |" in lines[3] and "| 1.00 | - |" in lines[2]
