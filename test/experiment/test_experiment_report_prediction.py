"""The model beside the sweep: the calibration cache, the bac model, T_[D] of the Monte
Carlo against hand-derived values and the model's own simulation, the discrepancy, and
the report with the model on the fixture of test_experiment_report."""
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from mt_robot.model.calibration import load_calibration
from mt_robot.model.profiles import TabulatedProfile
from mt_robot.model.transport import TransportModel, simulate_bacs
from mt_sim_bridge.experiment import prediction, report, report_cli
from test_experiment_report import SPEC, parse, read_csv, write_results



def constant_calibration(path: Path, thrust: float = 1.0, gamma: float = 10.0,
                         v_open: float = 0.1) -> Path:
    """A calibration with constant thrust: every bac with a contact moves thrust / gamma."""
    path.write_text(yaml.safe_dump({"thrust": {"phase": [0.0, 0.5], "force": [thrust, thrust]},
                                    "gamma": gamma, "v_open": v_open}))
    return path


def test_the_model_runs_as_many_periods_as_a_trial_had_on_its_stretch():
    """From the gait's start a trial ran its start ramp and period_cap periods; from the
    start line, period_cap periods (the model has no ramp to run)."""
    from mt_gait.gait import GaitParams
    params = GaitParams(period=2.0, ramp_time=1.0)
    assert prediction.model_cap({"period_cap": 40}, params, []) == 40.5
    assert prediction.model_cap({"period_cap": 40, "measure_from": "gait_start"}, params,
                                []) == 40.5
    assert prediction.model_cap({"period_cap": 40, "measure_from": "pad_exit"}, params,
                                []) == 40.0


# ---------------------------------------------------------------- the cache


def test_inputs_follow_the_params_file_and_the_spec():
    default = prediction.calibration_inputs(SPEC, "default", 2, 2)
    cm = prediction.calibration_inputs(SPEC, "cm", 2, 2)
    assert cm.params.lift_amplitude == 0.6 and default.params.lift_amplitude != 0.6
    assert replace(cm.params, lift_amplitude=default.params.lift_amplitude) == default.params
    assert default.robot.n_modules == 2 and default.command_rate > 0


def test_cache_calibrates_once_per_inputs_and_never_reuses_another(tmp_path):
    calls = []

    def fake(inputs, path):
        calls.append(inputs)
        constant_calibration(path)

    inputs = prediction.calibration_inputs(SPEC, "default", 2, 2)
    path, computed = prediction.cached_calibration(inputs, tmp_path, fake)
    assert computed and path.exists() and len(calls) == 1
    again, computed = prediction.cached_calibration(inputs, tmp_path, fake)
    assert again == path and not computed and len(calls) == 1
    others = [prediction.calibration_inputs(SPEC, "default", 3, 2),       # robot
              prediction.calibration_inputs(SPEC, "cm", 2, 2),            # gait
              replace(inputs, world=replace(inputs.world, friction=0.5)),         # world
              replace(inputs, command_rate=50.0),
              replace(inputs, periods=3)]
    for other in others:
        _, computed = prediction.cached_calibration(other, tmp_path, fake)
        assert computed
    assert len({o.key() for o in others} | {inputs.key()}) == 6
    assert len(list(tmp_path.glob("*.yaml"))) == 6 and not list(tmp_path.glob(".*"))


def test_a_failed_calibration_leaves_no_file(tmp_path):
    def broken(inputs, path):
        path.write_text("half")
        raise RuntimeError("pybullet died")

    inputs = prediction.calibration_inputs(SPEC, "default", 2, 2)
    with pytest.raises(RuntimeError):
        prediction.cached_calibration(inputs, tmp_path, broken)
    assert not (tmp_path / inputs.file_name()).exists()


def test_real_calibration_of_a_short_robot(tmp_path):
    inputs = prediction.calibration_inputs(SPEC, "default", 2, 1)
    path, computed = prediction.cached_calibration(inputs, tmp_path)
    assert computed
    profile, gamma, v_open = load_calibration(path)
    model = prediction.bac_model(path, inputs.params.period)
    assert model.tau == inputs.params.period / 2 and model.gamma == gamma > 0
    assert model.v_open == v_open > 0
    assert model.profile.mean == pytest.approx(profile.mean, rel=1e-6)


# ---------------------------------------------------------------- the bac model


def test_folded_profile_is_the_mean_of_the_two_halves():
    profile = TabulatedProfile(np.array([0.0, 0.25, 0.5, 0.75]), np.array([1.0, 2.0, 3.0, 4.0]))
    folded = prediction.folded_profile(profile)
    # f(s / 2) and f(s / 2 + 1 / 2), linear between samples and across the wrap (4 -> 1)
    assert folded.force == pytest.approx([(1 + 3) / 2, (1.5 + 3.5) / 2, (2 + 4) / 2,
                                          (2.5 + 2.5) / 2])
    assert folded.mean == pytest.approx(profile.mean)


def test_the_speed_matched_model_walks_at_v_open(tmp_path):
    # thrust 3 N, gamma 10: C_s = 0.3 m/s against a v_open of 0.1 m/s
    model = prediction.bac_model(constant_calibration(tmp_path / "c.yaml", thrust=3.0),
                                 period=2.0)
    matched = prediction.speed_matched(model)
    assert model.c_s == pytest.approx(0.3) and matched.c_s == pytest.approx(0.1)
    assert matched.gamma == pytest.approx(30.0)
    assert (matched.profile, matched.tau, matched.v_open) == (model.profile, model.tau, 0.1)
    # without loss 0.55 m takes 5.5 bacs at C_s = v_open, 2.75 periods
    exact = prediction.predict(matched, 0.0, 2, (0.55,), cap=100, n_trials=50).times(0.55)
    assert exact.mean.value == pytest.approx(2.75, rel=1e-6)


def test_crossing_is_linear_within_the_bac():
    displacement = np.array([[0.1, 0.2, 0.3], [0.05, 0.1, 0.15], [0.3, 0.4, 0.5]])
    bacs = prediction.crossing_periods(displacement, 0.25)
    assert bacs[0] == pytest.approx(2.5) and np.isnan(bacs[1])
    assert bacs[2] == pytest.approx(0.25 / 0.3)


def test_constant_thrust_gives_the_negative_binomial_time(tmp_path):
    # thrust 1 N, gamma 10: a bac with any contact moves 0.1 m/s for tau = 1 s (period 2 s).
    # D = 0.55 m needs m = 6 such bacs, the last one half: T = (bacs to the 6th) - 0.5.
    # Bacs to the 6th success, p = 1 - b^N: mean m / p, variance m (1 - p) / p^2.
    model = prediction.bac_model(constant_calibration(tmp_path / "c.yaml"), period=2.0)
    b, n, trials = 0.5, 2, 20000
    p = 1 - b ** n
    result = prediction.predict(model, b, n, (0.55,), cap=100, n_trials=trials, seed=3)
    times = result.times(0.55)
    mean_periods = (6 / p - 0.5) / 2
    sd_periods = np.sqrt(6 * (1 - p) / p ** 2) / 2
    assert times.reached == trials and not times.mean.censored
    assert times.mean.value == pytest.approx(mean_periods, abs=4 * sd_periods / np.sqrt(trials))
    assert times.sd.value == pytest.approx(sd_periods, rel=0.05)
    # without loss every trial takes exactly 5.5 bacs = 2.75 periods
    exact = prediction.predict(model, 0.0, n, (0.55,), cap=100, n_trials=50).times(0.55)
    assert exact.sd.value == pytest.approx(0.0, abs=1e-6)
    assert exact.mean.value == pytest.approx(2.75, rel=1e-6)


def test_prediction_matches_the_models_own_displacement():
    # P(T_[D] <= k periods) = P(D-hat after 2k bacs >= D), from the same seeded Monte Carlo
    model = TransportModel(tau=1.0)      # raised parabola, 1 m/s, stride 1 m per bac
    b, n, trials, seed, distance = 0.6, 3, 5000, 7, 12.3
    result = prediction.predict(model, b, n, (distance,), cap=20, n_trials=trials, seed=seed)
    bacs = simulate_bacs(model, b, n, 40, trials, seed)
    displacement = np.cumsum(bacs, axis=1) * model.tau
    samples = result.samples[distance]
    for k in (7, 9, 12, 20):
        assert np.mean(samples <= k) == pytest.approx(np.mean(displacement[:, 2 * k - 1]
                                                              >= distance), abs=1e-12)


def test_model_trials_past_the_cap_are_censored_there():
    model = TransportModel(tau=1.0)
    result = prediction.predict(model, 0.3, 1, (5.0,), cap=4, n_trials=2000)
    times = result.times(5.0)
    # 5 m at about 1 m per bac takes about 5 of the 8 bacs of 4 periods, and b = 0.3
    # loses 2.4 of them on average: some trials make it, some do not
    assert 0 < times.reached < times.n and times.mean.censored
    assert np.nanmax(result.samples[5.0]) <= 4


# ---------------------------------------------------------------- the discrepancy


def times(values, caps=None):
    caps = caps or [50] * len(values)
    return report.transport_times(values, caps)


def test_discrepancy_names_a_slower_model_and_its_spread():
    d = prediction.discrepancy(times([10, 11, 12, 13, 14] * 4), times([14, 16, 18, 20, 22] * 4))
    assert d.mean == pytest.approx(0.5) and d.spread == pytest.approx(1.0)
    assert d.words == "model 50% slower; model spread 2x the simulation's"


def test_discrepancy_within_noise_and_with_censoring():
    # the simulation's mean is a lower bound (>= 13) the model's 13.5 is above: agreement
    d = prediction.discrepancy(times([10, 12, 14, None], [10, 12, 14, 16]),
                               times([12, 13, 14, 15]))
    assert d.words.startswith("means agree within noise")
    assert "simulation's figures are lower bounds (1 of 4 did not reach D)" in d.words
    # a lower bound (>= 21.5) above the model's 19: the gap is at least the one measured,
    # within the noise or not (it was called agreement)
    beyond = prediction.discrepancy(times([10, 12, 14, None], [10, 12, 14, 50]),
                                    times([11, 12, 13, 40]))
    assert beyond.words.startswith("model 12% faster at least; ")
    flat = prediction.discrepancy(times([3.2, 3.2]), times([3.0, 3.5, 4.0]))
    assert flat.spread is None
    assert flat.words.endswith("the simulation has no spread, the model an sd of 0.5 periods")
    none = prediction.discrepancy(times([None, None], [50, 50]), times([10, 12]))
    assert none.mean is None and none.words == ("the simulation never reached D: no "
                                                "comparison of times")


def test_discrepancy_of_a_single_simulated_trial_compares_no_spread():
    """A spec of one seed: one trial a cell, whose spread is unknown, not 0."""
    d = prediction.discrepancy(times([10.0]), times([11, 12, 13, 14]))
    assert d.mean == pytest.approx(0.25) and d.spread is None
    assert d.words == "model 25% slower; one trial in the simulation: no spread to compare"


# ---------------------------------------------------------------- the report with the model


def seed_cache(folder: Path) -> None:
    """Put hand-made calibrations where the report will look for the fixture's cells."""
    for gait in SPEC["gaits"]:
        for n in SPEC["n_modules"]:
            inputs = prediction.calibration_inputs(SPEC, gait, n, 2)
            cache = folder / "calibration"
            cache.mkdir(parents=True, exist_ok=True)
            constant_calibration(cache / inputs.file_name(), thrust=n * 0.5)


def test_report_with_the_model_uses_the_cache_and_compares(tmp_path):
    folder = write_results(tmp_path / "sweep")
    seed_cache(folder)
    assert report_cli.run(parse([str(folder), "--model-trials", "500"])) == 0
    out = folder / "report"
    calibrations = read_csv(out / "calibration.csv")
    assert len(calibrations) == 4 and {c["computed_now"] for c in calibrations} == {"0"}
    assert {c["stack_as_in_the_bags"] for c in calibrations} == {"no bag to check"}
    comparison = read_csv(out / "model_comparison.csv")
    assert len(comparison) == 16   # 8 cells, the calibrated and the speed-matched model
    calibrated = [r for r in comparison if r["model"] == "calibrated"]
    cell = next(r for r in calibrated if (r["gait"], r["rugosity"], r["N"])
                == ("default", "0.1", "2"))
    # default on R_g = 0.1 loses no bac: every model trial takes 0.6 m / (0.1 m/s * 1 s)
    # = 6 bacs = 3 periods, against the simulation's 10, 12, 14
    assert float(cell["b_hat"]) == 0.0 and float(cell["model_mean"]) == pytest.approx(3.0)
    assert float(cell["sim_mean"]) == pytest.approx(12.0)
    assert float(cell["mean_relative_difference"]) == pytest.approx(-0.75)
    assert cell["in_words"].startswith("model 75% faster")
    # N = 4's thrust of 2 N gives C_s = 0.2 m/s, twice its v_open of 0.1 m/s: 0.6 m is 3 bacs
    # = 1.5 periods in the calibrated model, 6 bacs = 3 periods in the speed-matched one
    # (gamma = 2 N / 0.1 m/s), against the simulation's 8 and 9 (two reached)
    long = {r["model"]: r for r in comparison
            if (r["gait"], r["rugosity"], r["N"]) == ("default", "0.1", "4")}
    assert float(long["calibrated"]["model_mean"]) == pytest.approx(1.5)
    assert float(long["speed-matched"]["model_mean"]) == pytest.approx(3.0)
    assert float(long["speed-matched"]["sim_mean"]) == pytest.approx(8.5)
    assert float(long["speed-matched"]["mean_relative_difference"]) == \
        pytest.approx((3.0 - 8.5) / 8.5)
    boxes = read_csv(out / "fig4e.csv")
    assert {r["source"] for r in boxes} == {"simulation", "model"} and len(boxes) == 16
    # 4C: the model's T_[D] beside the shortest and longest robot's, at every D (2 bacs,
    # 1 period, per 0.2 m for N = 2 on R_g = 0.1, as above)
    lines = [r for r in read_csv(out / "fig4c.csv") if r["source"] == "model"]
    assert {(r["gait"], r["rugosity"], r["N"]) for r in lines} == {
        ("default", rugosity, n) for rugosity in ("0.1", "0.3") for n in ("2", "4")}
    assert len(lines) == 8
    assert [float(r["median"]) for r in lines if (r["rugosity"], r["N"]) == ("0.1", "2")] \
        == pytest.approx([1.0, 3.0])
    text = (out / "summary.md").read_text()
    assert "## Model against simulation: T_[D = 60 cm] (gait periods)" in text
    assert "| default | 0.1 | 2 | 0.000 | 12 ± 2 (3/3) | 3 ± 0 (500/500) | -75% |" in text
    matched = text.split("## Speed-matched model against simulation: T_[D = 60 cm]")[1]
    assert "| default | 0.1 | 4 | 0.000 | 8.5 ± 0.707 (2/2) | 3 ± " in matched
    assert "cached" in text


def test_the_key_follows_the_calibration_code(monkeypatch):
    inputs = prediction.calibration_inputs(SPEC, "default", 2, 2)
    before = inputs.key()
    monkeypatch.setattr(prediction, "CALIBRATION_CODE",
                        prediction.CALIBRATION_CODE + ("mt_robot.model.transport",))
    assert inputs.key() != before


def test_a_stack_unlike_the_bags_is_named(tmp_path):
    # the synthetic bag's gait ran with a period of 1 s; the stack in force has another
    from mt_robot.analysis.synthetic import SyntheticRun, write_synthetic_bag
    folder = write_results(tmp_path / "sweep")
    write_synthetic_bag(folder / "bags" / "default-N2-R0.1-s0", SyntheticRun(n_modules=2))
    results = report.load_results(folder)
    inputs = prediction.calibration_inputs(SPEC, "default", 2, 2)
    assert inputs.params.period != 1.0
    matches, differences = prediction.sweep_match(inputs, results)
    assert matches == "no"
    assert f"period = 1.0 in the bag, {inputs.params.period!r} now" in differences
    assert any(d.startswith("gait parameter(s) ") and "lift_amplitude" in d
               for d in differences)
    assert not any("URDF" in d for d in differences)    # the same robot
    other = prediction.calibration_inputs(SPEC, "default", 4, 2)
    assert prediction.sweep_match(other, results) == ("no bag to check", [])
    document = {**inputs.params.as_dict()}
    assert prediction.stack_differences(inputs, document, inputs.robot.to_urdf()) == []
    assert prediction.stack_differences(inputs, document, "<robot/>") == [
        "another robot description (URDF)"]
