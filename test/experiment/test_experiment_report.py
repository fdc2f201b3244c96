"""``matter-transport experiment report``: reading a results folder, censored statistics,
the tables and every output file, on a hand-made results folder of the schema.

The expected numbers are worked out by hand from the fixture below, not by the code.
"""
import argparse
import csv
import json
import math

import matplotlib.image
import numpy as np
import pytest
import yaml

from mt_sim_bridge.experiment import figures, report, report_cli

DISTANCES = (0.2, 0.6)
COLUMNS = (["spec_hash", "trial_id", "gait", "n_modules", "rugosity", "seed", "distribution",
            "outcome", "periods_run", "distance"]
           + [f"periods_to_{d * 100:g}cm" for d in DISTANCES]
           + ["b_hat", "b_hat_low", "b_hat_high", "tau_u_ratio_mean", "v_open",
              "speed_bl_per_cycle", "v_over_v_open_mean", "lateral_drift", "heading_change",
              "wall_s", "cpu_s", "bag"])
SPEC = {"name": "fixture", "n_modules": [2, 4], "rugosity": [0.1, 0.3], "seeds": [0, 1, 2, 3],
        "gaits": {"default": {}, "cm": {"lift_amplitude": 0.6}},
        "distances": list(DISTANCES), "period_cap": 50, "distribution": "uniform",
        "reference_periods": 6}

#: (gait, N, R_g) -> one (outcome, periods_run, periods to 0.2 m, to 0.6 m) per seed
CELLS = {
    ("default", 2, 0.1): [("reached", 10, 4, 10), ("reached", 12, 5, 12),
                          ("reached", 14, 6, 14)],
    ("default", 2, 0.3): [("reached", 20, 7, 20), ("reached", 30, 9, 30),
                          ("stalled", 50, 15, None), ("rolled_over", 12, None, None)],
    ("default", 4, 0.1): [("reached", 8, 3, 8), ("reached", 9, 3, 9)],
    ("default", 4, 0.3): [("reached", 16, 5, 16), ("left_terrain", 7, 6, None)],
    ("cm", 2, 0.1): [("reached", 11, 4, 11), ("reached", 13, 5, 13)],
    ("cm", 2, 0.3): [("reached", 22, 8, 22), ("stalled", 50, 20, None)],
    ("cm", 4, 0.1): [("reached", 9, 3, 9), ("reached", 10, 4, 10)],
    ("cm", 4, 0.3): [("reached", 17, 6, 17), ("reached", 19, 6, 19)],
}
#: per-bac tau_u / tau of each trial: lost bacs (0) on R_g = 0.3 only
RATIOS = {0.1: [0.9, 0.8, 1.0, 0.7], 0.3: [0.0, 0.5, 0.25, 0.75, 0.0]}
V_RATIOS = {0.1: [0.95, 1.0, 0.9], 0.3: [0.6, 0.8, 0.7]}


def trial_documents():
    """The trials.jsonl documents of the fixture, JSON types as the engine writes them."""
    documents = []
    for (gait, n, rugosity), trials in CELLS.items():
        for seed, (outcome, run, to20, to60) in enumerate(trials):
            trial_id = f"{gait}-N{n}-R{rugosity:g}-s{seed}"
            document = {c: None for c in COLUMNS}
            document.update(
                spec_hash="abc123", trial_id=trial_id, gait=gait, n_modules=n,
                rugosity=rugosity, seed=seed, distribution="uniform", outcome=outcome,
                periods_run=float(run), distance=0.7 if to60 else 0.3,
                periods_to_20cm=to20, periods_to_60cm=to60, v_open=0.14,
                bag=f"bags/{trial_id}", v_over_v_open=V_RATIOS[rugosity],
                tau_u_ratio=RATIOS[rugosity], periods_to={"0.2": to20, "0.6": to60})
            documents.append(document)
    return documents


def write_results(folder, documents=None, tail=""):
    """A results folder of the schema: both tables, v_open.json and spec.yaml; ``tail``
    is appended to trials.jsonl (e.g. a line cut short)."""
    folder.mkdir(parents=True, exist_ok=True)
    documents = trial_documents() if documents is None else documents
    with open(folder / "trials.csv", "w", newline="") as stream:
        writer = csv.writer(stream)
        writer.writerow(COLUMNS)
        writer.writerows([["" if d[c] is None else d[c] for c in COLUMNS] for d in documents])
    (folder / "trials.jsonl").write_text("".join(json.dumps(d) + "\n" for d in documents)
                                         + tail)
    (folder / "v_open.json").write_text(json.dumps(
        {f"{g}/{n}": {"v_open": 0.14, "v_open_bl": 0.7 if n == 2 else 0.35,
                      "tau_u_ratio": 0.98} for g in ("default", "cm") for n in (2, 4)}))
    (folder / "spec.yaml").write_text(yaml.safe_dump(SPEC, sort_keys=True))
    return folder


@pytest.fixture
def results_dir(tmp_path):
    return write_results(tmp_path / "sweep")


def parse(argv):
    parser = argparse.ArgumentParser(prog="matter-transport experiment report")
    report_cli.add_arguments(parser)
    return parser.parse_args(argv)


def read_csv(path):
    with open(path, newline="") as stream:
        return list(csv.DictReader(stream))


# ---------------------------------------------------------------- reading


def test_load_results_reads_every_trial_and_its_lists(results_dir):
    results = report.load_results(results_dir)
    assert len(results.trials) == 19
    assert results.distances == DISTANCES
    assert results.gaits == ["default", "cm"]        # the gait without overrides first
    assert results.sizes == [2, 4] and results.rugosities == [0.1, 0.3]
    trial = next(t for t in results.trials if t.trial_id == "default-N2-R0.3-s3")
    assert trial.outcome == "rolled_over" and trial.periods_to == {0.2: None, 0.6: None}
    assert trial.tau_u_ratio == tuple(RATIOS[0.3]) and trial.periods_run == 12


def test_a_retried_trial_counts_once_with_its_last_document(results_dir):
    documents = trial_documents()
    again = dict(documents[0], periods_to={"0.2": 4, "0.6": 11})
    write_results(results_dir, documents + [again])
    results = report.load_results(results_dir)
    assert len(results.trials) == 19
    assert next(t for t in results.trials
                if t.trial_id == documents[0]["trial_id"]).periods_to[0.6] == 11


def test_a_line_cut_short_by_a_running_sweep_is_left_out(results_dir):
    write_results(results_dir, tail='{"spec_hash": "abc123", "trial_id": "cm-N')
    assert len(report.load_results(results_dir).trials) == 19


@pytest.mark.parametrize("damage, message", [
    ("missing", "trials.jsonl: no such file"),
    ("two_specs", "holds trials of 2 specs"),
    ("outcome", "unknown outcome(s) exploded"),
    ("number", "trial 'default-N2-R0.3-s0': bad or missing value"),
    ("key", "trial 'default-N2-R0.3-s1': bad or missing value (KeyError"),
    ("pairs", "trial 'default-N2-R0.3-s2': bad or missing value (ValueError: bacs_per_pair "
              "and lost_per_pair have [1, 2] entries, not one per leg pair (2))"),
    ("more_lost", "trial 'default-N2-R0.3-s2': bad or missing value (ValueError: "
                  "lost_per_pair [1, 4] exceeds bacs_per_pair [3, 3])"),
    ("not_counts", "trial 'default-N2-R0.3-s2': bad or missing value (ValueError: "
                   "bacs_per_pair is '33', not a list of counts)"),
])
def test_unusable_folders_are_named(tmp_path, damage, message):
    documents = trial_documents()
    folder = tmp_path / "bad"
    if damage == "two_specs":
        documents[1]["spec_hash"] = "other"
    elif damage == "outcome":
        documents[2]["outcome"] = "exploded"
    elif damage == "number":
        documents[3]["periods_run"] = "many"
    elif damage == "key":
        del documents[4]["periods_to"]
    elif damage == "pairs":
        documents[5].update(bacs_per_pair=[3, 3], lost_per_pair=[1])
    elif damage == "more_lost":
        documents[5].update(bacs_per_pair=[3, 3], lost_per_pair=[1, 4])
    elif damage == "not_counts":
        documents[5].update(bacs_per_pair="33", lost_per_pair=[1, 0])
    if damage != "missing":
        write_results(folder, documents)
    with pytest.raises(report.ResultsError) as error:
        report.load_results(folder)
    assert message in str(error.value)


# ---------------------------------------------------------------- censored statistics


def test_all_reached_gives_plain_statistics():
    times = report.transport_times([10, 12, 14], [10, 12, 14])
    assert (times.n, times.reached, times.censored) == (3, 3, 0)
    assert times.mean.value == 12 and times.sd.value == pytest.approx(2.0)
    assert (times.median.value, times.q25.value, times.q75.value) == (12, 11, 13)
    assert not any(q.censored for q in (times.mean, times.sd, times.median, times.q25,
                                        times.q75))


def test_not_reached_trials_are_censored_where_they_stopped():
    # 20 and 30 reached; one stalled at the cap 50; one rolled over after 12 periods.
    times = report.transport_times([20, 30, None, None], [20, 30, 50, 12],
                                   ["reached", "reached", "stalled", "rolled_over"])
    assert (times.n, times.reached, times.censored) == (4, 2, 2)
    assert times.outcomes == {"reached": 2, "stalled": 1, "rolled_over": 1}
    # values 12 (censored), 20, 30, 50 (censored): mean 28, sd sqrt(808 / 3)
    assert times.mean.value == pytest.approx(28.0) and times.mean.censored
    assert times.sd.value == pytest.approx(np.sqrt(808 / 3)) and times.sd.censored
    # the censored 12 sorts first, so every quantile may rise: all are lower bounds
    assert times.median.value == pytest.approx(25.0) and times.median.censored
    assert times.q25.censored and times.q75.censored
    assert times.mean.text() == "≥ 28"
    # the censored sample's sd may be above or below the true one: not a bound
    assert times.sd.text() == f"≈ {np.sqrt(808 / 3):.3g}"
    assert (times.minimum, times.maximum) == (12, 50)


def test_outcomes_are_counted_at_the_tables_distance():
    """A trial that reached 30 cm and stalled short of 60 cm reached the 30 cm table's
    distance: it was counted stalled there too (2 trials: 2 reached, 1 stalled)."""
    def trial(seed, to_30, to_60, outcome):
        return report.Trial(f"t{seed}", "default", 3, 0.32, seed, outcome, 15.5,
                            {0.3: to_30, 0.6: to_60}, 0.1, "bags/x")
    trials = [trial(0, 2.0, 9.0, "reached"), trial(1, 2.6, None, "stalled")]
    at_30, at_60 = report.trial_times(trials, 0.3), report.trial_times(trials, 0.6)
    assert (at_30.reached, at_30.outcomes) == (2, {"reached": 2})
    assert (at_60.reached, at_60.outcomes) == (1, {"reached": 1, "stalled": 1})


def test_a_quantile_below_every_censored_value_is_exact():
    # 1..7 reached, one stalled at 50: q25 (position 1.75, neighbours 2 and 3) is exact,
    # q75 (position 5.25, neighbours 6 and 7) too, the max-side ones would not be
    times = report.transport_times([1, 2, 3, 4, 5, 6, 7, None], [1, 2, 3, 4, 5, 6, 7, 50])
    assert times.q25.value == pytest.approx(2.75) and not times.q25.censored
    assert times.median.value == pytest.approx(4.5) and not times.median.censored
    assert times.q75.value == pytest.approx(6.25) and not times.q75.censored
    assert times.mean.censored
    upper = report.transport_times([1, 2, None], [1, 2, 50])
    assert upper.median.value == 2 and not upper.median.censored
    assert upper.q75.censored       # position 1.5: its upper neighbour is the censored 50


def test_empty_cell_has_no_statistics():
    times = report.transport_times([], [])
    assert times.n == 0 and times.mean.value is None and times.mean.text() == "–"


def test_pooled_loss_counts_every_lost_bac(results_dir):
    results = report.load_results(results_dir)
    losses = report.losses(results)
    # default on R_g = 0.3: 4 + 2 trials, 5 bacs each, 2 lost each -> 12 of 30
    loss = losses[("default", 0.3)]
    assert (loss.trials, loss.rate.lost, loss.rate.n) == (6, 12, 30)
    assert loss.rate.b_hat == pytest.approx(0.4)
    assert loss.rate.low < 0.4 < loss.rate.high
    assert losses[("cm", 0.1)].rate.lost == 0 and losses[("cm", 0.1)].rate.n == 16


# ---------------------------------------------------------------- the command


def test_report_without_model_writes_every_file(results_dir, capsys):
    assert report_cli.run(parse([str(results_dir), "--no-model"])) == 0
    out = results_dir / "report"
    for figure in ("fig4b", "fig4c", "fig4d", "fig4e", "figS5", "speed"):
        image = matplotlib.image.imread(out / f"{figure}.png")
        assert image.ndim == 3 and image.shape[0] > 100
        assert (out / f"{figure}.csv").exists()
    printed = capsys.readouterr()
    assert str(out / "summary.md") in printed.out
    # the fixture's bags do not exist: said, not hidden
    assert "Fig. 4B: 19 trial(s) without a complete bag were skipped" in printed.err
    assert not (out / "model_comparison.csv").exists()


def test_transport_time_table_counts_censored_trials(results_dir):
    report_cli.run(parse([str(results_dir), "--no-model"]))
    rows = {(r["gait"], float(r["rugosity"]), int(r["N"])): r
            for r in read_csv(results_dir / "report" / "transport_times.csv")}
    assert len(rows) == 8
    cell = rows[("default", 0.3, 2)]
    assert (cell["trials"], cell["reached"], cell["stalled"], cell["rolled_over"],
            cell["left_terrain"]) == ("4", "2", "1", "1", "0")
    assert float(cell["mean"]) == pytest.approx(28.0) and cell["mean_is_lower_bound"] == "1"
    plain = rows[("default", 0.1, 2)]
    assert (float(plain["mean"]), float(plain["sd"]), float(plain["median"]),
            float(plain["iqr"])) == pytest.approx((12.0, 2.0, 12.0, 2.0))
    assert plain["mean_is_lower_bound"] == "0"
    edge = rows[("default", 0.3, 4)]
    assert (edge["reached"], edge["left_terrain"]) == ("1", "1")
    # the left_terrain trial enters at its 7 periods: mean (16 + 7) / 2
    assert float(edge["mean"]) == pytest.approx(11.5)


def test_summary_has_the_tables_with_the_counts(results_dir):
    report_cli.run(parse([str(results_dir), "--no-model"]))
    text = (results_dir / "report" / "summary.md").read_text()
    assert "## Transport time T_[D = 60 cm] per gait, R_g and N (gait periods)" in text
    assert "| default | 0.3 | 2 | 2/4 | 1 stalled, 1 rolled over | ≥ 28 |" in text
    assert "| default | 0.1 | 2 | 3/3 | – | 12 | 2 | 12 | 2 [11, 13] |" in text
    assert "| default | 0.3 | 6 | 12/30 | 0.400 |" in text
    assert "19 trials" in text
    assert "Outcomes: 15 reached, 2 stalled, 1 rolled over, 1 left terrain." in text
    assert "Left out (`--no-model`)." in text
    assert "## Speed per gait, R_g and N" in text
    assert "A_v of the feedback gaits" not in text      # the fixture has no feedback gait


def test_joints_past_their_limits_are_tabled_where_the_trials_have_the_figures(results_dir):
    report_cli.run(parse([str(results_dir), "--no-model"]))
    assert "Joints past their limits" not in (results_dir / "report" / "summary.md").read_text()
    assert not (results_dir / "report" / "joint_limits.csv").exists()   # results from before
    documents = trial_documents()
    for k, document in enumerate(documents):
        if (document["gait"], document["n_modules"], document["rugosity"]) == ("default", 2, 0.3):
            document.update(past_limit_max=[0.2, 0.6, 0.4, 1.1][k % 4],
                            past_limit_share=[0.01, 0.03, 0.02, 0.1][k % 4],
                            body_load_share=[0.1, 0.2, 0.3, 0.2][k % 4])
    folder = write_results(results_dir.parent / "with_limits", documents)
    report_cli.run(parse([str(folder), "--no-model"]))
    rows = read_csv(folder / "report" / "joint_limits.csv")
    assert len(rows) == 1   # the only cell whose trials have the figures
    row = rows[0]
    assert (row["gait"], row["rugosity"], row["N"], row["trials"]) == ("default", "0.3", "2", "4")
    assert float(row["median_past_limit_max"]) == pytest.approx(0.5)
    assert float(row["largest_past_limit_max"]) == pytest.approx(1.1)
    assert float(row["mean_past_limit_share"]) == pytest.approx(0.04)
    assert float(row["mean_body_load_share"]) == pytest.approx(0.2)
    text = (folder / "report" / "summary.md").read_text()
    assert "## Joints past their limits and load off the feet per gait, R_g and N" in text
    assert "| default | 0.3 | 2 | 4 | 0.5 | 1.1 | 4.0 % | 20.0 % |" in text


def test_within_group_fit_leaves_out_the_trend_between_groups():
    """Across groups y rises with x, within each it falls: the fit is the within one."""
    groups = np.array([2, 2, 2, 4, 4])
    x, y = np.array([0.1, 0.2, 0.3, 0.5, 0.6]), np.array([0.9, 0.8, 0.7, 1.6, 1.4])
    r, slope = report.within_group_fit(groups, x, y)
    # centred: x (-0.1, 0, 0.1, -0.05, 0.05), y (0.1, 0, -0.1, 0.1, -0.1)
    assert slope == pytest.approx(-0.03 / 0.025)
    assert r == pytest.approx(-0.03 / math.sqrt(0.025 * 0.04))
    assert np.corrcoef(x, y)[0, 1] > 0.8          # what pooling the groups would say
    assert report.within_group_fit(groups, np.array([0.0] * 5), y) is None
    # constant within each group: centring leaves rounding (~1e-17), not a slope
    assert report.within_group_fit(groups, np.array([0.1, 0.1, 0.1, 0.7, 0.7]), y) is None


def test_the_speed_against_the_load_off_the_feet_is_fitted_within_each_n(results_dir):
    report_cli.run(parse([str(results_dir), "--no-model"]))
    assert not (results_dir / "report" / "load_speed.csv").exists()   # results from before
    loads = {("default", 2, 0.3): ([0.1, 0.2, 0.3, 0.2], [0.9, 0.8, 0.7, 0.8]),
             ("default", 4, 0.3): ([0.5, 0.6], [1.6, 1.4]),
             ("default", 2, 0.1): ([0.0, 0.0, 0.0], [0.9, 1.0, 1.1])}
    documents = trial_documents()
    for document in documents:
        cell = (document["gait"], document["n_modules"], document["rugosity"])
        if cell in loads:
            share, speed = (values[document["seed"]] for values in loads[cell])
            document.update(past_limit_max=0.1, past_limit_share=0.0, body_load_share=share,
                            v_over_v_open=[speed - 0.1, speed + 0.1])
    folder = write_results(results_dir.parent / "with_loads", documents)
    report_cli.run(parse([str(folder), "--no-model"]))
    rows = {(r["gait"], r["rugosity"]): r for r in read_csv(folder / "report" / "load_speed.csv")}
    assert set(rows) == {("default", "0.3"), ("default", "0.1")}
    rough = rows["default", "0.3"]
    assert rough["trials"] == "6"
    # N = 2: slope -1 about its means; N = 4: -2; together sxy -0.03, sxx 0.025, syy 0.04
    assert float(rough["within_n_slope"]) == pytest.approx(-1.2)
    assert float(rough["within_n_correlation"]) == pytest.approx(-0.03 / math.sqrt(0.001))
    flat = rows["default", "0.1"]
    assert (flat["trials"], flat["within_n_correlation"], flat["within_n_slope"]) == ("3", "", "")
    text = (folder / "report" / "summary.md").read_text()
    assert "## Speed against the load off the feet per gait and R_g" in text
    assert "| default | 0.3 | 6 | -0.95 | -1.2 |" in text
    assert "| default | 0.1 | 3 | – | – |" in text


def test_b_hat_per_leg_pair_pools_the_seeds_and_leaves_out_trials_without_counts(results_dir):
    report_cli.run(parse([str(results_dir), "--no-model"]))
    assert not (results_dir / "report" / "b_hat_per_pair.csv").exists()   # results from before
    counts = {("default", 4, 0.3): [([10, 10, 10, 10], [1, 2, 3, 0]),
                                    ([10, 10, 10, 10], [1, 0, 1, 4])],
              ("default", 2, 0.3): [([5, 5], [1, 0])] * 3 + [None]}   # the last from before
    documents = trial_documents()
    for document in documents:
        cell = (document["gait"], document["n_modules"], document["rugosity"])
        if cell in counts and counts[cell][document["seed"]] is not None:
            document["bacs_per_pair"], document["lost_per_pair"] = counts[cell][document["seed"]]
    folder = write_results(results_dir.parent / "with_pairs", documents)
    report_cli.run(parse([str(folder), "--no-model"]))
    rows = [(r["N"], r["pair"], r["trials"], r["bacs"], r["lost"], float(r["b_hat"]))
            for r in read_csv(folder / "report" / "b_hat_per_pair.csv")]
    assert rows == [("2", "0", "3", "15", "3", 0.2), ("2", "1", "3", "15", "0", 0.0),
                    ("4", "0", "2", "20", "2", 0.1), ("4", "1", "2", "20", "2", 0.1),
                    ("4", "2", "2", "20", "4", 0.2), ("4", "3", "2", "20", "4", 0.2)]
    text = (folder / "report" / "summary.md").read_text()
    assert "## Loss rate b-hat per gait, R_g, N and leg pair" in text
    assert "| default | 0.3 | 2 | 3 | 0.200 (15) | – | 0.000 (15) |" in text
    assert "| default | 0.3 | 4 | 2 | 0.100 (20) | 0.150 (40) | 0.200 (20) |" in text


def test_a_one_module_robots_pair_is_its_heads():
    table = report.pair_loss_table([["default", 0.3, 1, 0, 2, 10, 1, 0.1]])
    assert "| default | 0.3 | 1 | 2 | 0.100 (10) | – | – |" in table


def test_the_summary_says_where_t_d_counts_from(results_dir):
    """A spec written before ``measure_from`` existed measured from the gait's start; one
    from the pad's exit says so beside every table it changes."""
    report_cli.run(parse([str(results_dir), "--no-model"]))
    text = (results_dir / "report" / "summary.md").read_text()
    assert "period cap 50 gait periods; measured from the gait's start." in text
    assert "T_[D] is in gait periods from the gait's start." in text
    assert "the bridge's steady speed after the start ramp" in text
    (results_dir / "spec.yaml").write_text(yaml.safe_dump({**SPEC, "measure_from": "pad_exit"}))
    report_cli.run(parse([str(results_dir), "--no-model"]))
    text = (results_dir / "report" / "summary.md").read_text()
    line = "the start line, where no foot can be on the flat start pad any more"
    assert f"period cap 50 gait periods; measured from {line}." in text
    assert f"T_[D] is in gait periods from {line}. A trial" in text
    assert "stalled at the period cap, or before the start line" in text
    assert "on the measured stretch, from the start line past the start pad" in text


def test_figure_csvs_hold_the_plotted_data(results_dir):
    report_cli.run(parse([str(results_dir), "--no-model", "--distance", "0.2"]))
    out = results_dir / "report"
    boxes = read_csv(out / "fig4e.csv")
    assert len(boxes) == 8 and {r["source"] for r in boxes} == {"simulation"}
    assert {r["D"] for r in boxes} == {"0.2"}
    cell = next(r for r in boxes if (r["gait"], r["rugosity"], r["N"]) == ("default", "0.3", "2"))
    assert (cell["trials"], cell["reached"]) == ("4", "3")
    lines = read_csv(out / "fig4c.csv")
    # first gait only, N = 2 and 4, both R_g, both D
    assert len(lines) == 8 and {r["gait"] for r in lines} == {"default"}
    speeds = read_csv(out / "fig4d.csv")
    assert len(speeds) == 8
    cell = next(r for r in speeds if (r["gait"], r["rugosity"], r["N"]) == ("cm", "0.3", "2"))
    assert cell["cycles"] == "6" and float(cell["median"]) == pytest.approx(0.7)
    cdf = read_csv(out / "figS5.csv")
    assert len(cdf) == 4 * len(figures.S5_GRID)       # 2 gaits x 2 R_g
    at_zero = next(r for r in cdf if (r["gait"], r["rugosity"], r["tau_u_ratio"])
                   == ("default", "0.3", "0"))
    # two of five bacs lost: the empirical CDF at 0 is 0.4, as is G(0) = b-hat
    assert float(at_zero["empirical_cdf"]) == pytest.approx(0.4)
    assert float(at_zero["model_G"]) == pytest.approx(0.4)


def test_the_headline_distance_is_the_papers_where_measured_else_the_largest(results_dir):
    report_cli.run(parse([str(results_dir), "--no-model"]))
    assert {r["D"] for r in read_csv(results_dir / "report" / "fig4e.csv")} == {"0.6"}
    (results_dir / "spec.yaml").write_text(yaml.safe_dump({**SPEC, "distances": [0.1, 0.2]}))
    documents = trial_documents()
    for document in documents:
        document["periods_to"]["0.1"] = None
    (results_dir / "trials.jsonl").write_text("".join(json.dumps(d) + "\n" for d in documents))
    assert report_cli.run(parse([str(results_dir), "--no-model"])) == 0
    assert {r["D"] for r in read_csv(results_dir / "report" / "fig4e.csv")} == {"0.2"}


def test_a_distance_the_sweep_did_not_measure_exits_2(results_dir, capsys):
    assert report_cli.run(parse([str(results_dir), "--no-model", "--distance", "0.5"])) == 2
    assert capsys.readouterr().err.strip() == (
        "matter-transport experiment report: --distance = 0.5 is not allowed; expected a "
        "distance the sweep measured T_[D] for: 0.2, 0.6 m")


@pytest.mark.parametrize("argv, message", [
    (["--model-trials", "0"], "argument --model-trials: '0' is not allowed; expected an "
                              "integer >= 1"),
    (["--calibration-periods", "21"], "argument --calibration-periods: '21' is not allowed; "
                                      "expected an integer from 1 to 20"),
    (["--bags-per-cell", "some"], "argument --bags-per-cell: 'some' is not allowed"),
    (["--distance", "-1"], "argument --distance: '-1' is not allowed; expected a finite "
                           "number > 0 m"),
])
def test_bad_options_exit_2_with_one_line(results_dir, capsys, argv, message):
    with pytest.raises(SystemExit) as stop:
        parse([str(results_dir)] + argv)
    assert stop.value.code == 2
    assert message in capsys.readouterr().err


def test_a_folder_without_results_exits_2(tmp_path, capsys):
    assert report_cli.run(parse([str(tmp_path), "--no-model"])) == 2
    assert "trials.jsonl: no such file" in capsys.readouterr().err


def test_fig4b_takes_each_cycle_from_the_bag(results_dir, capsys):
    # N = 2, period 1 s, bac 0.5 s: in cycle 1 legs 0 and 1 lose their bac (mean
    # tau_u / tau (0 + 0 + 1 + 1) / 4 = 0.5), in cycle 3 leg 0 keeps half of it (0.875);
    # the synthetic body moves at v_open times that share, so v / v_open equals it
    from mt_robot.analysis.synthetic import MS, Placement, SyntheticRun, write_synthetic_bag
    run = SyntheticRun(n_modules=2, placements={
        (0, 1): Placement(0, 0), (1, 1): Placement(0, 0), (0, 3): Placement(0, 250 * MS)})
    write_synthetic_bag(results_dir / "bags" / "default-N2-R0.1-s0", run)
    broken = results_dir / "bags" / "default-N2-R0.1-s1"
    broken.mkdir()
    (broken / "metadata.yaml").write_text("not a bag")
    documents = trial_documents()
    documents[0]["v_open"] = run.v_open * run.period / 1e9        # m per cycle
    write_results(results_dir, documents)
    assert report_cli.run(parse([str(results_dir), "--no-model", "--bags-per-cell", "1"])) == 0
    rows = read_csv(results_dir / "report" / "fig4b.csv")
    assert [int(r["cycle"]) for r in rows] == [0, 1, 2, 3, 4, 5]
    assert {r["trial_id"] for r in rows} == {"default-N2-R0.1-s0"}
    expected = [1.0, 0.5, 1.0, 0.875, 1.0, 1.0]
    assert [float(r["tau_u_ratio_mean"]) for r in rows] == pytest.approx(expected)
    assert [float(r["v_over_v_open"]) for r in rows] == pytest.approx(expected, rel=1e-6)
    # one bag per cell is enough: the broken one is never opened here ...
    assert "left out" not in capsys.readouterr().err
    # ... but with two per cell it is, and it is named, not fatal
    assert report_cli.run(parse([str(results_dir), "--no-model", "--bags-per-cell", "2"])) == 0
    assert f"Fig. 4B: bag {broken} left out" in capsys.readouterr().err


def test_equal_times_have_no_spread():
    """Ten flat-ground seeds that all take the same time: sd 0, not numpy's rounding residue
    (4.68e-16, which made the model's spread '2.5e+14x the simulation's')."""
    times = report.transport_times([3.3166666666666664] * 10, [40.0] * 10)
    assert times.sd.value == 0.0


def test_one_trial_has_no_sd():
    times = report.transport_times([12.5], [40.0])
    assert (times.n, times.mean.value, times.sd.value, times.sd.text()) == (1, 12.5, None, "–")


def test_every_censored_statistic_is_flagged_in_the_csvs(results_dir):
    """default, R_g 0.3, N = 2 to 0.2 m: 7, 9 reached, the rolled-over trial censored at its
    12 periods, the stalled one reached 0.2 m at 15: sorted 7, 9, 12 (censored), 15. q25
    (between 7 and 9) is exact; the median, q75, the IQR and the mean can rise, and the sd
    is the censored sample's. summary.md marks each with ≥; so must the CSVs."""
    report_cli.run(parse([str(results_dir), "--no-model", "--distance", "0.2"]))
    out = results_dir / "report"
    times = next(r for r in read_csv(out / "transport_times.csv")
                 if (r["gait"], r["rugosity"], r["N"]) == ("default", "0.3", "2"))
    assert (float(times["q25"]), float(times["median"]), float(times["q75"])) == \
        pytest.approx((8.5, 10.5, 12.75))
    assert {k: times[k] for k in times if k.endswith(("_lower_bound", "_censored"))} == {
        "mean_is_lower_bound": "1", "median_is_lower_bound": "1", "sd_is_censored": "1",
        "q25_is_lower_bound": "0", "q75_is_lower_bound": "1", "iqr_is_lower_bound": "1"}
    box = next(r for r in read_csv(out / "fig4e.csv")
               if (r["gait"], r["rugosity"], r["N"]) == ("default", "0.3", "2"))
    assert {k: box[k] for k in box if k.endswith(("_lower_bound", "_censored"))} == {
        "median_is_lower_bound": "1", "q25_is_lower_bound": "0", "q75_is_lower_bound": "1",
        "mean_is_lower_bound": "1", "sd_is_censored": "1"}
    plain = next(r for r in read_csv(out / "fig4c.csv")
                 if (r["rugosity"], r["N"], r["D"]) == ("0.1", "2", "0.2"))
    assert [plain[k] for k in plain if k.endswith(("_lower_bound", "_censored"))] == ["0"] * 5


@pytest.mark.parametrize("damage, message", [
    (lambda f: (f / "trials.jsonl").write_bytes(b'{"trial_id": "\xff"}\n'),
     "trials.jsonl: not UTF-8 text (byte 0xff at offset 14)"),
    (lambda f: ((f / "trials.jsonl").unlink(), (f / "trials.jsonl").mkdir()),
     "trials.jsonl: cannot be read (Is a directory)"),
    (lambda f: (f / "trials.jsonl").write_text(
        (f / "trials.jsonl").read_text() + "[1]\n"), "trials.jsonl: line 20 is not a JSON "
                                                    "object of a trial's fields"),
    (lambda f: (f / "v_open.json").write_text("[1, 2]"),
     "v_open.json: expected a JSON object of gait/N entries"),
    (lambda f: (f / "v_open.json").write_text('{"default/2": 0.14}'),
     "v_open.json: expected a JSON object of gait/N entries"),
    (lambda f: (f / "v_open.json").write_bytes(b"\xfe{}"), "v_open.json: not UTF-8 text (byte 0xfe at offset 0)"),
    (lambda f: (f / "spec.yaml").write_bytes(b"name: \xff\n"), "spec.yaml: not UTF-8 text"),
    (lambda f: (f / "spec.yaml").write_text(yaml.safe_dump({**SPEC, "distances": ["abc"]})),
     "spec.yaml: distances[0] = 'abc' is not allowed"),
    (lambda f: (f / "spec.yaml").write_text(yaml.safe_dump({**SPEC, "distances": 0.6})),
     "spec.yaml: distances = 0.6 is not allowed; expected a non-empty list"),
])
def test_unreadable_or_malformed_files_exit_2_with_one_line(results_dir, capsys, damage,
                                                             message):
    """Files a user edited or a disk damaged: one line naming the file, no traceback."""
    damage(results_dir)
    assert report_cli.run(parse([str(results_dir), "--no-model"])) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err
    assert not (results_dir / "report").exists()


def test_the_fit_to_g_allows_for_the_contact_samples_step(results_dir):
    """tau_u / tau is measured on the bridge's 60 Hz contact samples, 1/60 of the default
    gait's 1 s bac: b_hat.csv gives that step and the KS p-value that allows for it, never
    below the continuous test's."""
    report_cli.run(parse([str(results_dir), "--no-model"]))
    rows = read_csv(results_dir / "report" / "b_hat.csv")
    assert rows and all(float(r["ks_resolution"]) == pytest.approx(1 / 60) for r in rows)
    assert all(float(r["ks_p_value_sampled"]) >= float(r["ks_p_value"]) for r in rows)


def test_fig4c_marks_a_censored_quartile_as_a_lower_bound():
    """4C drew the IQR band of a cell whose q75 censored trials move as if exact; only the
    median had its hollow triangle."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots()
    # 7 of 10 reached: q25 and the median exact, q75 moved by the three censored at 40
    times = [report.transport_times([3, 4, 4, 5, 5, 6, 7, None, None, None],
                                    [3, 4, 4, 5, 5, 6, 7, 40, 40, 40])] * 2
    figures._band(ax, np.array([0.3, 0.6]), times, "C0", "-", "N = 3")
    hollow = [line for line in ax.lines if line.get_marker() == "^"]
    marked = sorted(float(y) for line in hollow for y in line.get_ydata())
    assert not times[0].median.censored and times[0].q75.censored
    assert marked == [times[0].q75.value] * 2
    plt.close(fig)


def test_fig4e_keeps_its_legend_off_the_boxes(results_dir, tmp_path, monkeypatch):
    """The legend sat inside each panel, over some N's boxes (a model box at R_g = 0.32 was
    hidden under it); it is below the panel now, and the panel has room above its tallest
    box for the reached/trials label."""
    saved = []
    monkeypatch.setattr(figures, "_write", lambda fig, *args: saved.append(fig) or [])
    results = report.load_results(results_dir)
    figures.fig4e(results, max(results.distances), {}, tmp_path)
    [fig] = saved
    fig.canvas.draw()
    for ax in fig.axes:
        legend = ax.get_legend().get_window_extent()
        assert legend.y1 <= ax.get_window_extent().y0   # under the axes, not over the data
        tallest = max(line.get_ydata().max() for line in ax.lines if len(line.get_ydata()))
        low, high = ax.get_ylim()   # more than matplotlib's own 5 % margin above it
        assert high - tallest > 0.06 * (high - low)
