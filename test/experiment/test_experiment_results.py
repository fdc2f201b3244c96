"""Results that survive: rows appended as trials end, resumption after SIGKILL and Ctrl-C,
refusal of another spec's folder (mt_sim_bridge.experiment.results, ``experiment run``)."""
import csv
import json
import os
import re
import signal
import subprocess
import sys

import numpy as np
import pytest
import yaml

from mt_robot.tools.cli import main
from mt_sim_bridge.experiment.results import (CSV_FILE, JSONL_FILE, ResultsDir, ResultsError,
                                              columns)
from mt_sim_bridge.experiment.spec import parse_spec
from test_support.processes import BIN_DIR
from test_support.ros import wait_until

TINY = {"name": "tiny", "n_modules": [2, 3], "rugosity": [0.0, 0.17], "seeds": [0],
        "distances": [0.3], "period_cap": 3, "reference_periods": 2}


def fields(trial_id: str, **extra) -> dict:
    return {"trial_id": trial_id, "gait": "default", "n_modules": 2, "rugosity": 0.0,
            "seed": 0, "distribution": "uniform", "outcome": "stalled", "periods_run": 3.0,
            "run_up_periods": 1.5, "distance": 0.1, "periods_to_30cm": None, "tau_u_ratio": [0.5], **extra}


def test_columns_follow_the_schema():
    spec = parse_spec({**TINY, "distances": [0.3, 0.6]})
    assert columns(spec) == [
        "spec_hash", "trial_id", "gait", "n_modules", "rugosity", "seed", "distribution",
        "outcome", "periods_run", "run_up_periods", "distance", "periods_to_30cm", "periods_to_60cm", "b_hat",
        "b_hat_low", "b_hat_high", "tau_u_ratio_mean", "v_open", "speed_bl_per_cycle",
        "v_over_v_open_mean", "lateral_drift", "heading_change", "past_limit_max",
        "past_limit_share", "body_load_share", "wall_s", "cpu_s", "bag"]


def test_prepare_keeps_only_rows_in_both_tables_and_drops_torn_lines(tmp_path):
    spec = parse_spec(TINY)
    results = ResultsDir(tmp_path, spec)
    assert results.prepare() == set()
    results.append(fields("a"))
    results.append(fields("b", distance=0.25))
    # a kill between the two appends: c is in trials.jsonl only; then a torn csv line
    with open(tmp_path / JSONL_FILE, "a") as stream:
        stream.write('{"trial_id": "c"}\n{"trial_id": "d", "gait"')
    with open(tmp_path / CSV_FILE, "a") as stream:
        stream.write(f"{spec.hash()},e,default,2")
    (tmp_path / "bags" / ".e.partial").mkdir()
    assert results.prepare() == {"a", "b"}
    lines = (tmp_path / CSV_FILE).read_text().splitlines()
    assert len(lines) == 3 and lines[2].startswith(f"{spec.hash()},b,default,2,0.0,0,uniform,"
                                                   "stalled,3.0,1.5,0.25,,")
    documents = [json.loads(line) for line in (tmp_path / JSONL_FILE).read_text().splitlines()]
    assert [(d["trial_id"], d["tau_u_ratio"]) for d in documents] == [("a", [0.5]), ("b", [0.5])]
    assert not list((tmp_path / "bags").iterdir())


@pytest.mark.parametrize("later", [("past_limit_max", "past_limit_share", "body_load_share"),
                                   ("body_load_share",)])
def test_a_folder_from_before_the_later_columns_resumes_with_them_empty(tmp_path, later):
    """A sweep interrupted before trials.csv had the ``later`` columns (the same spec:
    past_limit_max and past_limit_share, then body_load_share, were added in turn) resumes:
    its rows are kept, the header gains the columns, the old rows' cells are empty.
    Another header is still refused."""
    spec = parse_spec(TINY)
    results = ResultsDir(tmp_path, spec)
    results.prepare()
    results.append(fields("a", past_limit_max=0.4, past_limit_share=0.1, body_load_share=0.2))
    old = [c for c in columns(spec) if c not in later]
    with open(tmp_path / CSV_FILE, newline="") as stream:
        row = next(r for r in csv.DictReader(stream))
    with open(tmp_path / CSV_FILE, "w", newline="") as stream:
        writer = csv.writer(stream, lineterminator="\n")
        writer.writerow(old)
        writer.writerow([row[c] for c in old])
    documents = [json.loads(line) for line in (tmp_path / JSONL_FILE).read_text().splitlines()]
    for document in documents:
        for column in later:
            del document[column]
    (tmp_path / JSONL_FILE).write_text("".join(json.dumps(d) + "\n" for d in documents))
    assert results.prepare() == {"a"}
    with open(tmp_path / CSV_FILE, newline="") as stream:
        rows = list(csv.DictReader(stream))
    assert list(rows[0]) == columns(spec)
    assert [rows[0][c] for c in later] == [""] * len(later)
    with open(tmp_path / CSV_FILE, "w", newline="") as stream:
        csv.writer(stream, lineterminator="\n").writerow(old[:-1])
    with pytest.raises(ResultsError, match="has other columns"):
        results.prepare()


@pytest.mark.parametrize("table", [CSV_FILE, JSONL_FILE])
def test_a_table_that_is_not_utf8_is_refused_and_left_as_it_was(tmp_path, table):
    """A damaged byte in a table: resuming ended in a traceback (NotText); now one line
    naming the file, and both tables as they were."""
    spec = parse_spec(TINY)
    results = ResultsDir(tmp_path, spec)
    results.prepare()
    results.append(fields("a"))
    with open(tmp_path / table, "ab") as stream:
        stream.write(b"\xff\n")
    before = {name: (tmp_path / name).read_bytes() for name in (CSV_FILE, JSONL_FILE)}
    with pytest.raises(ResultsError) as info:
        results.prepare()
    assert str(info.value).startswith(f"{tmp_path / table}: not UTF-8 text (byte 0xff at "
                                      "offset ")
    assert {name: (tmp_path / name).read_bytes() for name in before} == before


def test_a_folder_without_its_spec_file_is_refused_to_another_spec_and_left_as_it_was(
        tmp_path):
    results = ResultsDir(tmp_path, parse_spec(TINY))
    results.prepare()
    results.append(fields("a"))
    (tmp_path / "spec.yaml").unlink()
    with pytest.raises(ResultsError, match="holds rows of spec hash"):
        ResultsDir(tmp_path, parse_spec({**TINY, "seeds": [1]})).prepare()
    assert not (tmp_path / "spec.yaml").exists()
    assert results.prepare() == {"a"}


def test_numpy_floats_are_written_as_numbers(tmp_path):
    # the analysis hands some figures over as numpy scalars (b-hat's interval)
    results = ResultsDir(tmp_path, parse_spec(TINY))
    results.prepare()
    results.append(fields("a", b_hat=np.float64(0.25), b_hat_high=np.float64(1 / 3)))
    assert csv_rows(tmp_path)[0]["b_hat"] == "0.25"
    assert float(csv_rows(tmp_path)[0]["b_hat_high"]) == 1 / 3


def test_resuming_rewrites_a_csv_cell_from_its_jsonl_document(tmp_path):
    # a folder written before the fix above: its csv held numpy's text in some cells
    results = ResultsDir(tmp_path, parse_spec(TINY))
    results.prepare()
    results.append(fields("a", b_hat_high=0.5))
    path = tmp_path / CSV_FILE
    path.write_text(path.read_text().replace(",0.5,", ",np.float64(0.5),"))
    assert results.prepare() == {"a"}
    assert csv_rows(tmp_path)[0]["b_hat_high"] == "0.5"


def csv_rows(out) -> list[dict]:
    with open(out / CSV_FILE, newline="") as stream:
        return list(csv.DictReader(stream))


def test_another_specs_folder_is_refused(tmp_path, capsys):
    ResultsDir(tmp_path, parse_spec(TINY)).prepare()
    with pytest.raises(ResultsError, match="holds the results of another spec"):
        ResultsDir(tmp_path, parse_spec({**TINY, "seeds": [1]})).prepare()
    path = tmp_path / "other.yaml"
    path.write_text(yaml.safe_dump({**TINY, "period_cap": 4}))
    assert main(["experiment", "run", str(path), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "holds the results of another spec" in err


@pytest.mark.ros
def test_a_killed_run_resumes_with_only_the_missing_trials(tmp_path):
    spec_path = tmp_path / "tiny.yaml"
    spec_path.write_text(yaml.safe_dump(TINY))
    out = tmp_path / "out"
    command = [str(BIN_DIR / "matter-transport"), "experiment", "run", str(spec_path), "--out",
               str(out), "--jobs", "1", "--no-progress"]
    # its own process group: SIGKILL reaches the worker too, as a power cut would
    first = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                             start_new_session=True)
    try:
        wait_until(lambda: _rows(out) >= 1 or first.poll() is not None, 120,
                   "the first row of trials.csv")
    finally:
        os.killpg(first.pid, signal.SIGKILL)
        first.wait()
    kept = (out / CSV_FILE).read_text().splitlines()[1:]
    assert 1 <= len(kept) < 4, "the run ended before it could be killed"
    second = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert second.returncode == 0, second.stdout + second.stderr
    assert f"{4 - len(kept)} trials run, {len(kept)} already done, 0 failed" in second.stdout
    rows = (out / CSV_FILE).read_text().splitlines()[1:]
    assert rows[:len(kept)] == kept    # the rows of the first run, untouched
    ids = [row.split(",")[1] for row in rows]
    assert sorted(ids) == ["default-N2-R0-s0", "default-N2-R0.17-s0", "default-N3-R0-s0",
                           "default-N3-R0.17-s0"]
    bags = sorted(p.name for p in (out / "bags").iterdir())
    assert bags == sorted(ids + ["v_open-default-N2", "v_open-default-N3"])
    for name in bags:   # each file named for its folder, as rosbag2 names it
        assert {p.name for p in (out / "bags" / name).iterdir()} == \
            {f"{name}_0.mcap", "metadata.yaml"}
    assert len((out / JSONL_FILE).read_text().splitlines()) == 4


@pytest.mark.ros
def test_ctrl_c_ends_a_run_with_its_rows_kept_and_says_how_to_resume(tmp_path):
    """Ctrl-C (SIGINT to the process group, as a terminal sends it) with the progress bar
    on: exit 130, the rows written kept, the message the last thing on stderr (the bar's
    last line used to come after it), and the same command resumes, its bar counting the
    jobs left with an ETA."""
    spec_path = tmp_path / "tiny.yaml"
    spec_path.write_text(yaml.safe_dump(TINY))
    out = tmp_path / "out"
    command = [str(BIN_DIR / "matter-transport"), "experiment", "run", str(spec_path), "--out",
               str(out), "--jobs", "1"]
    first = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True, start_new_session=True)
    try:
        wait_until(lambda: _rows(out) >= 1 or first.poll() is not None, 120,
                   "the first row of trials.csv")
        os.killpg(first.pid, signal.SIGINT)
        _, err = first.communicate(timeout=60)
    finally:
        if first.poll() is None:
            os.killpg(first.pid, signal.SIGKILL)
            first.wait()
    kept = (out / CSV_FILE).read_text().splitlines()[1:]
    assert 1 <= len(kept) < 4, "the run ended before it could be interrupted"
    assert first.returncode == 130, err
    assert "Traceback" not in err, err
    assert err.rstrip("\n").splitlines()[-1] == (
        "experiment run: interrupted; the rows written are kept, run the "
        "same command again to resume"), err
    second = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert second.returncode == 0, second.stdout + second.stderr
    assert f"{4 - len(kept)} trials run, {len(kept)} already done, 0 failed" in second.stdout
    # the resumed run's bar counts the jobs left from none to all, with "elapsed<ETA" (no
    # ETA before the first ends)
    states = re.findall(r"(\d+)/(\d+) \[\d\d:\d\d<(\d\d:\d\d|\?)", second.stderr)
    total = 4 - len(kept)   # the v_open references ran before the first row
    assert states[0] == ("0", str(total), "?"), second.stderr
    assert states[-1][:2] == (str(total), str(total)), second.stderr
    assert all(eta != "?" for done, _, eta in states if done != "0"), second.stderr


def _rows(out) -> int:
    path = out / CSV_FILE
    return max(0, path.read_text().count("\n") - 1) if path.exists() else 0


if __name__ == "__main__":
    sys.exit(pytest.main([__file__]))
