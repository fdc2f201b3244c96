"""``bench gait``, ``sim``, ``can``, ``model``, ``analyze`` and ``record`` run end to end at a
tiny size and print their figure lines in the documented format (no timing is judged
here)."""
from __future__ import annotations

import re

import pytest

from test_support.processes import NodeProcess

pytestmark = pytest.mark.ros  # starts processes or DDS participants


NUMBER = r"\d+(\.\d+)?"

FIGURE = r"[\d,]+\.\d+"     # bench can's figures: 1,139,473.4 or 0.193
BENCHES = {
    "gait": (["--n-modules", "3", "--rate", "100", "--duration", "1"], [
        r"^bench gait: N = 3, 100 Hz, 1 s per loop$",
        r"^ +ticks/s +p50 ms +p99 ms +max ms +p99 rad +CPU/tick us +in tick us$",
        rf"^bare loop +{NUMBER}( +{NUMBER}){{6}}$",
        rf"^gait_node +{NUMBER}( +{NUMBER}){{6}}$",
        rf"^p99 phase error ratio gait_node / bare loop: {NUMBER} \(target <= 1\.5\)$",
        rf"^CPU per tick: {NUMBER} us \(target <= 150 us\)$",
    ]),
    "sim": (["--modules", "3", "--sim-time", "2", "--runs", "1"], [
        rf"^N = 3: raw +\d+ steps/s = +{NUMBER}x real time \( *{NUMBER}x per CPU s\) \| "
        rf"bridge +\d+ steps/s = +{NUMBER}x \( *{NUMBER}x per CPU s\) \| bridge/raw "
        rf"{NUMBER} \(per CPU s {NUMBER}\) \| lockstep +{NUMBER}x$",
        rf"^bridge/raw: median {NUMBER} \(per CPU s {NUMBER}; target >= 0\.75 for every N\): "
        r"(met|NOT met for N = 3)$",
    ]),
    "can": (["--duration", "0.2", "--actuators", "3"], [
        r"^bench can: 3 actuators at 150 Hz, 0\.2 s runs$",
        rf"^  pack_frames_per_s +{FIGURE}$",
        r"^  -> target >= 200,000 frames/s: (met|NOT met)$",
        rf"^  cycle_floor_ms +{FIGURE}$",
        rf"^  on_time_percent +{FIGURE}$",
        r"^  -> target >= 95 % on time: (met|NOT met)$",
        rf"^  latency_p99_ms +{FIGURE}$",
        rf"^  bus_load_percent +{FIGURE}$",
        r"^can_driver_node over DDS, 1 bus$",
        r"^  actuators +30$",
    ]),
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
                                           ("record", "--messages=-1"),
                                           ("gait", "--duration=0"), ("sim", "--runs=0"),
                                           ("sim", "--sim-time=1"), ("can", "--actuators=2"),
                                           ("can", "--duration=20")])
def test_bad_sizes_are_refused_with_one_line(bench, option):
    process = NodeProcess("matter-transport", "bench", bench, option)
    assert process.wait(timeout=60) == 2
    output = process.output()
    process.stop()
    assert f"argument {option.split('=')[0]}: '{option.split('=')[1]}' is not allowed" in output
    assert "Traceback" not in output


def test_bench_sim_refuses_a_rugosity_out_of_range():
    process = NodeProcess("matter-transport", "bench", "sim", "--rugosity", "3")
    assert process.wait(timeout=60) == 2
    output = process.output()
    process.stop()
    assert "bench sim: --rugosity 3 is not allowed; expected a number from 0 to 2" in output
    assert "Traceback" not in output
