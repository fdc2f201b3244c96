"""``bench gait``, ``sim``, ``can``, ``model``, ``analyze``, ``record`` and ``experiment`` run
end to end at a tiny size and print their figure lines in the documented format, each target
in the harness's one wording, ``<figure>: <value> (target >= <target>): met|missed`` (no
timing is judged here)."""
from __future__ import annotations

import re

import pytest

from test_support.processes import NodeProcess

pytestmark = pytest.mark.ros  # starts processes or DDS participants


NUMBER = r"\d+(\.\d+)?"
VERDICT = r"(met|missed)"

FIGURE = r"[\d,]+\.\d+"     # bench can's figures: 1,139,473.4 or 0.193
BENCHES = {
    "gait": (["--n-modules", "3", "--rate", "100", "--duration", "1"], [
        r"^bench gait: N = 3, 100 Hz, 1 s per loop$",
        r"^ +ticks/s +p50 ms +p99 ms +max ms +p99 rad +CPU/tick us +in tick us$",
        rf"^bare loop +{NUMBER}( +{NUMBER}){{6}}$",
        rf"^gait_node +{NUMBER}( +{NUMBER}){{6}}$",
        rf"^p99 phase error ratio gait_node / bare loop: {NUMBER} \(target <= 1\.5\): "
        rf"{VERDICT}$",
        rf"^CPU per tick: {NUMBER} us \(target <= 150 us\): {VERDICT}$",
    ]),
    "sim": (["--modules", "3", "--sim-time", "2", "--runs", "1"], [
        rf"^N = 3: raw +\d+ steps/s = +{NUMBER}x real time \( *{NUMBER}x per CPU s\) \| "
        rf"bridge +\d+ steps/s = +{NUMBER}x \( *{NUMBER}x per CPU s\) \| bridge/raw "
        rf"{NUMBER} \(per CPU s {NUMBER}\) \| lockstep +{NUMBER}x$",
        rf"^bridge/raw: median {NUMBER} \(per CPU s {NUMBER}\) over N = 3$",
        rf"^N = 3 bridge/raw: {NUMBER} \(per CPU s {NUMBER}; target >= 0\.75\): {VERDICT}$",
    ]),
    "can": (["--duration", "0.2", "--actuators", "3"], [
        r"^bench can: 3 actuators at 150 Hz, 0\.2 s runs$",
        rf"^  pack_frames_per_s +{FIGURE}$",
        rf"^  -> codec pack rate: [\d,]+ frames/s \(target >= 200,000 frames/s\): {VERDICT}$",
        rf"^  cycle_floor_ms +{FIGURE}$",
        rf"^  on_time_percent +{FIGURE}$",
        rf"^  -> cycles on time: {NUMBER} % \(target >= 95 %\): {VERDICT}$",
        rf"^  latency_p99_ms +{FIGURE}$",
        rf"^  bus_load_percent +{FIGURE}$",
        r"^can_driver_node over DDS, 1 bus$",
        r"^  actuators +30$",
    ]),
    "model": (["--trials", "2000", "--loop-trials", "50", "--repeats", "1", "--n", "4",
               "--t", "3"], [
        rf"^vectorized:  median {NUMBER} s wall, {NUMBER} s CPU  \(wall runs: {NUMBER} s\)$",
        rf"^python loop: median {NUMBER} s wall, {NUMBER} s CPU, scaled to 2000 trials",
        rf"^vectorized wall time: {NUMBER} s \(target <= 2 s\): {VERDICT}$",
        rf"^speed-up in wall time: \d+ x \(\d+ x in CPU time; target >= 50 x\): {VERDICT}$",
        rf"^same model: mean v-hat {NUMBER} \(vectorized\) vs {NUMBER} \(loop\), theory",
    ]),
    "analyze": (["--modules", "1", "--cycles", "3"], [
        rf"^synthetic bag: N = 1, 3 cycles, {NUMBER} MiB, written in {NUMBER} s$",
        r"^\d+ messages, median of 3:$",
        r"^  raw read \+ rclpy deserialize +\d+ msg/s$",
        r"^  analysis \(load \+ analyze\) +\d+ msg/s   ratio \d+\.\d\d$",
        rf"^analysis / raw read: \d+\.\d{{2,}} \(target >= 0\.7\): {VERDICT}$",
        r"^same messages from mcap's reader and the hand-made reader: yes \(bag: \d+ messages, "
        r"\d+ chunks, intact; cut at 60 %: \d+ messages, \d+ chunks, damage at byte \d+\)$",
        # (more digits where two would round across the target: 1.1004 is not "1.10")
        r"^mcap reader / hand-made reader analysis CPU time: \d+\.\d{2,} "
        r"\(median \d+ against \d+ ms; "
        r"target <= 1\.1\): (met, so mcap's reader should replace the hand-made one|missed, "
        r"so the hand-made reader is justified \(mcap's costs over 10 % more\))$",
    ]),
    "record": (["--rates", "200", "--seconds", "0.2", "--messages", "200"], [
        r"^writer alone, \d+-byte messages, median of 5 x 200:$",
        r"^  mcap Writer \(bare\) +\d+ msg/s$",
        r"^  BagWriter +\d+ msg/s   ratio \d+\.\d\d$",
        r"^ +200 +\d\.\d{4} +\d+/s +\d\.\d{4} +\d+/s$",
        r"^sustained without drops: recorder_node \d+ msg/s, bare \d+ msg/s$",
        rf"^recorder_node / bare, sustained without drops: (\d+\.\d{{2,}} \(target >= 0\.8\): "
        rf"{VERDICT}|not measured \(the bare receiver dropped at every rate\))$",
        r"^capacity \(best median receive rate\): recorder_node \d+ msg/s, bare \d+ msg/s, "
        r"ratio \d+\.\d\d$",
    ]),
    "experiment": (["--runs", "1"], [
        rf"^N = 3, R_g = 0\.17, 4 periods: trial {NUMBER} s \({NUMBER} CPU s; simulation and "
        rf"bag alone {NUMBER} s\) \| raw stepping {NUMBER} s \({NUMBER} CPU s\) \| same "
        r"trajectory: yes$",
        rf"^N = 3 raw / trial: {NUMBER} \(per CPU s {NUMBER}; target >= 0\.9\): {VERDICT}$",
        rf"^N = 8 raw / trial: {NUMBER} \(per CPU s {NUMBER}; target >= 0\.9\): {VERDICT}$",
        rf"^1 job\(s\): 8 trials in {NUMBER} s = {NUMBER} trials per minute$",
        rf"^2 job\(s\): 8 trials in {NUMBER} s = {NUMBER} trials per minute$",
        rf"^speed-up of 2 jobs over 1: {NUMBER} \(target >= 1\.7\): {VERDICT}$",
        rf"^this machine's ceiling, a busy loop on 2 workers over 1: {NUMBER} \(the trials "
        r"reach \d+ % of it\)$",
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


@pytest.mark.parametrize("bench, option, allowed", [
    ("analyze", "--cycles=0", "an integer from 1 to 100000"),
    ("record", "--messages=-1", "an integer >= 1"),
    ("record", "--runs=0", "an integer from 1 to 20"),
    ("gait", "--duration=0", "an integer from 1 to 3600"),
    ("sim", "--runs=0", "an integer from 1 to 20"),
    ("sim", "--sim-time=1", "an integer from 2 to 120"),
    ("sim", "--rugosity=3", "a number from 0 to 2"),
    ("can", "--actuators=2", "an integer from 3 to 48"),
    ("can", "--duration=20", "a number in (0, 15]"),
    ("model", "--repeats=0", "an integer from 1 to 20"),
    ("experiment", "--runs=21", "an integer from 1 to 20")])
def test_bad_sizes_are_refused_with_one_line(bench, option, allowed):
    process = NodeProcess("matter-transport", "bench", bench, option)
    assert process.wait(timeout=60) == 2
    output = process.output()
    process.stop()
    name, value = option.split("=")
    # argparse names the option with its aliases: "argument --runs/--repeats: ..."
    assert re.search(rf"argument ([-\w]+/)*{name}(/[-\w]+)*: '{value}' is not allowed; "
                     rf"expected {re.escape(allowed)}$", output, re.MULTILINE), output
    assert "Traceback" not in output
