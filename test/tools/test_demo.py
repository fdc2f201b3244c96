"""``make demo`` for real: the Makefile's own commands (read with ``make -n``) run as
processes into a temporary folder, with a short ``--periods``; then the bag and the report
are checked."""
from __future__ import annotations

import json
import re
import shlex
import shutil
import subprocess
from pathlib import Path

import pytest

from mt_robot.bag.info import bag_info

pytestmark = pytest.mark.ros  # starts processes or DDS participants


ROOT = Path(__file__).resolve().parents[2]
PERIODS = 3


def demo_commands(out: Path) -> list[list[str]]:
    """The demo recipe as ``make`` would run it (venv taken as made), ``--periods`` cut."""
    # --no-print-directory: under another make (make test) the listing would also hold
    # "make[1]: Entering directory" lines
    listing = subprocess.run(["make", "-n", "--no-print-directory", "-o", ".venv/.installed",
                              "demo", f"OUT={out}"],
                             cwd=ROOT, capture_output=True, text=True, check=True).stdout
    commands = [shlex.split(line) for line in listing.splitlines() if line.strip()]
    periods = [c for c in commands if "--periods" in c]
    assert len(periods) == 1, listing  # the demo is one simulated, recorded trial
    at = periods[0].index("--periods")
    periods[0][at + 1] = str(PERIODS)
    return commands


@pytest.mark.skipif(shutil.which("make") is None, reason="make is not installed")
def test_make_demo_records_a_trial_and_reports_on_it(tmp_path):
    out = tmp_path / "out"
    for command in demo_commands(out):
        done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=60)
        assert done.returncode == 0, (command, done.stdout[-3000:], done.stderr[-3000:])
    printed = done.stdout
    assert f"report in {out / 'report'}" in printed and re.search(r"b-hat = ", printed)

    info = bag_info(out / "bag")
    assert info.complete and info.has_metadata_yaml and not info.being_written
    counts = {topic.name: count for topic, count in info.topics}
    for topic in ("/joint_commands", "/joint_states", "/contacts/intended",
                  "/contacts/measured", "/odom", "/clock", "/gait_parameters",
                  "/trial_summary"):
        assert counts.get(topic, 0) > 0, (topic, counts)
    # the trial ran its periods of sim time: ramp + PERIODS periods of the stack's gait
    duration = (info.counts.end_ns - info.counts.start_ns) / 1e9
    assert duration == pytest.approx(1.0 + PERIODS * 2.0, abs=0.5)

    summary = json.loads((out / "report" / "summary.json").read_text())
    assert summary["complete"] and summary["missing"] == []
    # the bridge's latched trial_summary reaches the report: how the trial ended
    assert summary["outcome"] == "completed", summary["trial_summary"]
    assert "trial: completed at t = " in printed
    assert summary["bacs"]["intended"] >= 12 * PERIODS - 12 and summary["bacs"]["observed"]
    assert (out / "report" / "bac_raster.png").read_bytes()[:4] == b"\x89PNG"
    assert (out / "logs" / "gait_node.log").exists()
