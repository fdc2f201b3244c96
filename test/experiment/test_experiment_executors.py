"""Executor equivalence: the same sweep on worker processes and on a local Ray instance
gives the same rows apart from wall and CPU time (mt_sim_bridge.experiment.executors)."""
import pytest
import yaml

from mt_robot.tools.cli import main
from mt_sim_bridge.experiment.results import read_rows

pytestmark = pytest.mark.ros  # starts processes or DDS participants


TINY = {"name": "tiny", "n_modules": [2], "rugosity": [0.0, 0.32], "seeds": [4],
        "gaits": {"default": {}, "slow": {"period": 2.5}}, "distances": [0.25],
        "period_cap": 2, "reference_periods": 2}
TIMES = ("wall_s", "cpu_s")


def test_local_and_ray_give_identical_rows(tmp_path):
    spec = tmp_path / "tiny.yaml"
    spec.write_text(yaml.safe_dump(TINY))
    runs = {}
    for executor in ("local", "ray"):
        out = tmp_path / executor
        assert main(["experiment", "run", str(spec), "--out", str(out), "--jobs", "2",
                     "--executor", executor, "--no-progress"]) == 0
        runs[executor] = {row["trial_id"]: {k: v for k, v in row.items() if k not in TIMES}
                          for row in read_rows(out)}
        runs[executor + " csv"] = sorted(_csv_without_times(out / "trials.csv"))
        runs[executor + " v_open"] = (out / "v_open.json").read_text()
    assert len(runs["local"]) == 4 and runs["local"] == runs["ray"]
    assert runs["local csv"] == runs["ray csv"]
    assert runs["local v_open"] == runs["ray v_open"]


def _csv_without_times(path) -> list[str]:
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    keep = [k for k, name in enumerate(header) if name not in TIMES]
    return [",".join(row.split(",")[k] for k in keep) for row in lines[1:]]
