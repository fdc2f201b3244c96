"""``bench model``, ``bench analyze`` and ``bench record`` run end to end at a tiny size and
print their figure lines in the documented format (no timing is judged here)."""
from __future__ import annotations

import re

import pytest

from test_support.processes import NodeProcess

NUMBER = r"\d+(\.\d+)?"

BENCHES = {
    "model": (["--trials", "2000", "--loop-trials", "50", "--repeats", "1", "--n", "4",
               "--t", "3"], [
        rf"^vectorized:  median {NUMBER} s wall, {NUMBER} s CPU  \(wall runs: {NUMBER} s\)  "
        r"target <= 2 s: (met|MISSED)$",
        rf"^python loop: median {NUMBER} s wall, {NUMBER} s CPU, scaled to 2000 trials",
        r"^speed-up: \d+ x wall, \d+ x CPU  target >= 50 x: (met|MISSED)$",
        rf"^same model: mean v-hat {NUMBER} \(vectorized\) vs {NUMBER} \(loop\), theory",
    ]),
    "analyze": (["--modules", "1", "--cycles", "3"], [
        rf"^synthetic bag: N = 1, 3 cycles, {NUMBER} MiB, written in {NUMBER} s$",
        r"^\d+ messages, median of 3:$",
        r"^  raw read \+ rclpy deserialize +\d+ msg/s$",
        r"^  analysis \(load \+ analyze\) +\d+ msg/s   ratio \d+\.\d\d$",
    ]),
    "record": (["--rates", "200", "--seconds", "0.2", "--messages", "200"], [
        r"^writer alone, \d+-byte messages, median of 5 x 200:$",
        r"^  mcap Writer \(bare\) +\d+ msg/s$",
        r"^  BagWriter +\d+ msg/s   ratio \d+\.\d\d$",
        r"^ +200 +\d\.\d{4} +\d+/s +\d\.\d{4} +\d+/s$",
        r"^sustained without drops: recorder_node \d+ msg/s, bare \d+ msg/s, ratio "
        r"(\d+\.\d\d|n/a)$",
        r"^capacity \(best median receive rate\): recorder_node \d+ msg/s, bare \d+ msg/s, "
        r"ratio \d+\.\d\d$",
    ]),
}


@pytest.mark.parametrize("bench", sorted(BENCHES))
def test_bench_prints_its_figures_at_a_tiny_size(bench):
    args, patterns = BENCHES[bench]
    process = NodeProcess("matter-transport", "bench", bench, *args)
    code = process.wait(timeout=120)
    output = process.output()
    process.stop()
    assert code == 0, output
    lines = output.splitlines()
    for pattern in patterns:
        assert any(re.search(pattern, line) for line in lines), (pattern, output)


@pytest.mark.parametrize("bench, option", [("analyze", "--cycles=0"),
                                           ("record", "--messages=-1")])
def test_bad_sizes_are_refused_with_one_line(bench, option):
    process = NodeProcess("matter-transport", "bench", bench, option)
    assert process.wait(timeout=60) == 2
    output = process.output()
    process.stop()
    assert f"argument {option.split('=')[0]}: '{option.split('=')[1]}' is not allowed" in output
    assert "Traceback" not in output
