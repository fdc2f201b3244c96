"""Experiment specs: validation with one-line errors (exit 2), defaults, canonical text,
hash, built-in specs (mt_sim_bridge.experiment.spec, ``experiment run``)."""
import re

import pytest
import yaml

from mt_robot.contract.paramfile import ConfigError
from mt_robot.tools.cli import main
from mt_sim_bridge.experiment.spec import BUILT_IN, SpecError, load_spec, parse_spec
from mt_sim_bridge.experiment.sweep import check_stacks, references_of, trials_of

MINIMAL = {"n_modules": [2, 3], "rugosity": [0.0, 0.17]}


@pytest.mark.parametrize("change, words", [
    ({"speed": 3}, ["'speed' is unknown", "known keys"]),
    ({"n_modules": [2, 17]}, ["n_modules[1] = 17", "an integer from 1 to 16"]),
    ({"n_modules": 3}, ["n_modules = 3", "a non-empty list"]),
    ({"rugosity": [0.1, "rough"]}, ["rugosity[1] = 'rough'", "a number from 0.0 to 2.0"]),
    ({"rugosity": [-0.1]}, ["rugosity[0] = -0.1", "a number from 0"]),
    ({"seeds": [1, 1]}, ["seeds = [1, 1] repeats a value"]),
    ({"seeds": [True]}, ["seeds[0] = True", "an integer from 0"]),
    ({"distances": [0.0]}, ["distances[0] = 0.0", "a number in (0.0, 100.0]"]),
    # values one name would stand for: two trials would share an id, two D a column
    ({"rugosity": [0, 0.0]}, ["rugosity[0] and rugosity[1] (0.0 and 0.0)", "R '0'"]),
    ({"rugosity": [0.1, 0.1000001]}, ["rugosity[0] and rugosity[1]", "R '0.1'"]),
    ({"distances": [1, 1.0]}, ["distances[0] and distances[1]", "'periods_to_100cm'"]),
    ({"distances": [0.6, 0.6000004]}, ["(0.6 and 0.6000004)", "'periods_to_60cm'"]),
    ({"period_cap": 2.5}, ["period_cap = 2.5", "an integer from 1"]),
    ({"distribution": "gamma"}, ["distribution = 'gamma'", "'uniform'"]),
    ({"gaits": {"fast": {"period": 0.1}}}, ["gaits.fast.period = 0.1", "0.2 to 20"]),
    ({"gaits": {"fast": {"speed": 1.0}}}, ["gaits.fast.speed is not a gait parameter"]),
    ({"gaits": {"back": {"direction": -1}}}, ["gaits.back.direction is not a gait parameter"]),
    ({"gaits": {"2fast": {}}}, ["gaits: name '2fast' is not allowed"]),
    ({"gaits": []}, ["gaits = []", "a mapping of gait names"]),
    # a feedback gait's settings are checked as gait_node checks its parameters
    ({"gaits": {"fb": {"feedback": 1}}}, ["gaits.fb.feedback = 1", "expected true or false"]),
    ({"gaits": {"fb": {"feedback": True, "feedback_gain": 11}}},
     ["gaits.fb.feedback_gain = 11", "0 to 10"]),
    ({"gaits": {"fb": {"feedback": True, "feedback_window": 2.5}}},
     ["gaits.fb.feedback_window = 2.5", "an integer from 1 to 1000"]),
    ({"gaits": {"fb": {"feedback": True, "feedback_source": "laser"}}},
     ["gaits.fb.feedback_source = 'laser'", "one of ['contacts', 'effort']"]),
    ({"gaits": {"fb": {"feedback": True, "feedback_gian": 1.0}}},
     ["gaits.fb.feedback_gian is not a gait parameter", "feedback_gain"]),
    ({"gaits": {"fb": {"feedback": True, "feedback_max_amplitude": 1.2}}},
     ["feedback_max_amplitude: 1.2 rad exceeds the body pitch joint limit"]),
    ({"gaits": {"fb": {"feedback": True, "vertical_amplitude": 0.4}}},
     ["vertical_amplitude: 0.4 rad exceeds feedback_max_amplitude 0.3 rad"]),
])
def test_a_bad_spec_is_one_line_naming_it_and_exit_2(tmp_path, capsys, change, words):
    path = tmp_path / "spec.yaml"
    path.write_text(yaml.safe_dump({**MINIMAL, **change}))
    assert main(["experiment", "run", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("experiment run: ")
    for word in words:
        assert word in err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("change, words, fits", [
    ({"period_cap": 1800, "measure_from": "gait_start"},
     "period_cap = 1800 is not allowed for gait default: its trials would run 3601 s of sim "
     "time (the 1 s ramp and 1800 periods of 2 s), at most 3600 s allowed", 1799),
    # from the pad's exit a trial may take period_cap periods to reach the start line too
    ({"period_cap": 900}, "period_cap = 900 is not allowed for gait default: its trials "
                          "would run 3601 s of sim time (the 1 s ramp and 1800 periods of 2 s "
                          "(period_cap to reach the start line, period_cap from it)), at most "
                          "3600 s allowed", 899),
    ({"reference_periods": 400, "gaits": {"slow": {"period": 10.0}}},
     "reference_periods = 400 is not allowed for gait slow: its trials would run 4001 s", 30),
])
def test_trials_that_would_run_too_long_are_refused_before_anything_runs(
        tmp_path, capsys, change, words, fits):
    path = tmp_path / "spec.yaml"
    path.write_text(yaml.safe_dump({**MINIMAL, **change}))
    assert main(["experiment", "run", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err
    assert not (tmp_path / "out").exists()
    assert check_stacks(parse_spec({**MINIMAL, **change, "period_cap": fits,
                                    "reference_periods": 6})) is None


def test_missing_required_key_and_a_missing_file(tmp_path, capsys):
    path = tmp_path / "spec.yaml"
    path.write_text(yaml.safe_dump({"n_modules": [3]}))
    assert main(["experiment", "run", str(path), "--out", str(tmp_path / "out")]) == 2
    assert "'rugosity' is missing" in capsys.readouterr().err
    assert main(["experiment", "run", "fig5", "--out", str(tmp_path / "out")]) == 2
    assert "neither a file nor a built-in spec" in capsys.readouterr().err


def test_a_spec_not_in_utf8_and_an_out_that_is_a_file_are_one_line(tmp_path, capsys):
    path = tmp_path / "spec.yaml"
    path.write_bytes("name: caf\u00e9\nn_modules: [3]\nrugosity: [0]\n".encode("latin-1"))
    assert main(["experiment", "run", str(path), "--out", str(tmp_path / "out")]) == 2
    assert capsys.readouterr().err.strip() == \
        f"experiment run: {path}: not UTF-8 text (byte 9: b'\\xe9')"
    taken = tmp_path / "a_file"
    taken.write_text("")
    for out in (taken, taken / "under"):
        assert main(["experiment", "run", "fig4-quick", "--out", str(out)]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1
        assert err.startswith(f"experiment run: --out {out}: cannot be used as a results folder")


def test_a_gait_the_robot_cannot_follow_is_refused_before_anything_runs(tmp_path, capsys):
    path = tmp_path / "spec.yaml"
    path.write_text(yaml.safe_dump({**MINIMAL, "gaits": {"wide": {"body_amplitude": 1.5}}}))
    assert main(["experiment", "run", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "gait wide, N = 2: body_amplitude: 1.5 rad exceeds" in err
    assert len(err.strip().splitlines()) == 1


def test_defaults_canonical_text_and_hash():
    spec = parse_spec(MINIMAL)
    assert spec.as_dict() == {"name": "custom", "n_modules": [2, 3], "rugosity": [0.0, 0.17],
                              "seeds": [0], "gaits": {"default": {}}, "distances": [0.6],
                              "measure_from": "pad_exit", "period_cap": 30, "distribution": "uniform",
                              "reference_periods": 6}
    again = parse_spec(yaml.safe_load(spec.canonical()))
    assert again == spec and again.hash() == spec.hash() and len(spec.hash()) == 12
    assert parse_spec({**MINIMAL, "seeds": [0, 1]}).hash() != spec.hash()
    assert parse_spec({**MINIMAL, "measure_from": "gait_start"}).hash() != spec.hash()


def test_the_grid_trial_ids_and_references():
    spec = parse_spec({**MINIMAL, "seeds": [3], "gaits": {"default": {}, "slow": {"period": 3}}})
    ids = [t.trial_id for t in trials_of(spec)]
    assert ids == ["default-N2-R0-s3", "default-N2-R0.17-s3", "default-N3-R0-s3",
                   "default-N3-R0.17-s3", "slow-N2-R0-s3", "slow-N2-R0.17-s3",
                   "slow-N3-R0-s3", "slow-N3-R0.17-s3"]
    assert dict(trials_of(spec)[-1].gait_overrides) == {"period": 3.0}
    references = references_of(spec)
    assert [t.trial_id for t in references] == ["v_open-default-N2", "v_open-default-N3",
                                                "v_open-slow-N2", "v_open-slow-N3"]
    assert all(t.rugosity == 0.0 and t.reference and t.period_cap == 6 for t in references)


@pytest.mark.parametrize("name", BUILT_IN)
def test_built_in_specs_load(name):
    spec = load_spec(name)
    gaits = dict(spec.gaits)
    assert spec.name == name and not gaits["default"]     # the open-loop gait as it is
    assert all(overrides for g, overrides in gaits.items() if g != "default")
    if name.startswith("fig4") or name == "feedback":
        assert dict(gaits["CM"])["vertical_amplitude"] > 0


def test_fig4_is_the_papers_protocol():
    spec = load_spec("fig4")
    assert spec.n_modules == (3, 4, 5, 6, 7, 8) and spec.rugosity == (0.0, 0.17, 0.32)
    assert spec.seeds == tuple(range(10)) and max(spec.distances) == 0.6
    assert spec.distances == (0.1, 0.2, 0.3, 0.4, 0.5, 0.6)      # Fig. 4C: T_[D] against D
    assert spec.period_cap == 40
    assert len(spec.grid()) == 6 * 3 * 10 * 2


def test_spec_error_for_yaml_that_does_not_parse(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("n_modules: [3\n")
    with pytest.raises(SpecError, match="not valid YAML"):
        load_spec(str(path))


def test_a_key_given_twice_is_refused_naming_it_and_its_line(tmp_path, capsys):
    """PyYAML keeps the last of two equal keys: the spec would run only the second list."""
    path = tmp_path / "spec.yaml"
    path.write_text("n_modules: [3, 4]\nrugosity: [0]\nn_modules: [5]\n")
    assert main(["experiment", "run", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"experiment run: {path}: line 3: key 'n_modules' is given twice in one "
                   "mapping; give each key once")
    path.write_text("n_modules: [3]\nrugosity: [0]\ngaits:\n  fast: {period: 1, period: 3}\n")
    with pytest.raises(SpecError, match="line 4: key 'period' is given twice"):
        load_spec(str(path))
    assert not (tmp_path / "out").exists()


def test_negative_zero_is_zero():
    """-0.0 passes ">= 0"; kept, R_g = -0.0 was a trial id of its own (R-0) and every trial
    on it failed (the terrain's uniform draw from 0 to -0)."""
    spec = parse_spec({"n_modules": [3], "rugosity": [-0.0]})
    assert spec.rugosity == (0.0,) and str(spec.rugosity[0]) == "0.0"
    assert [t.trial_id for t in trials_of(spec)] == ["default-N3-R0-s0"]
    assert "-0" not in spec.canonical()
    with pytest.raises(SpecError, match=r"rugosity\[0\] and rugosity\[1\] \(0.0 and 0.0\)"):
        parse_spec({"n_modules": [3], "rugosity": [0, -0.0]})


def test_a_distance_beyond_the_terrain_is_refused_before_anything_runs(tmp_path, capsys):
    """The terrain ends at x = 4.8 m (the params file's terrain_extent) and the robot starts
    at the origin: a trial to D = 6 m could only end left_terrain. From the pad's exit D
    counts from the start line, 0.2 m (the pad's end) plus the feet's reach (0.245 m for
    N = 2, 0.345 m for N = 3) ahead."""
    path = tmp_path / "spec.yaml"
    path.write_text(yaml.safe_dump({**MINIMAL, "distances": [0.6, 6.0],
                                    "measure_from": "gait_start"}))
    assert main(["experiment", "run", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == ("experiment run: distances[1] = 6.0 is not allowed; expected a number in "
                   "(0.0, terrain_extent's x_max (4.8)) m (the robot starts at x = 0 heading +x "
                   "and leaves the terrain past its end)")
    assert not (tmp_path / "out").exists()
    from_start = {**MINIMAL, "measure_from": "gait_start"}
    assert check_stacks(parse_spec({**from_start, "distances": [0.6, 4.7]})) is None
    with pytest.raises(ConfigError, match=re.escape(
            "distances[1] = 4.3 is not allowed; expected a number in (0.0, terrain_extent's "
            "x_max - the start line's 0.545 m for N = 3 (4.2552)) m")):
        check_stacks(parse_spec({**MINIMAL, "distances": [0.6, 4.3]}))
    assert check_stacks(parse_spec({**MINIMAL, "distances": [0.6, 4.25]})) is None


def test_a_results_folders_spec_without_a_newer_key_keeps_the_old_behaviour(tmp_path):
    """spec.yaml holds every key known when it was written: one from before measure_from
    measured from the gait's start, while a new spec without the key measures from the
    pad's exit."""
    path = tmp_path / "spec.yaml"
    path.write_text(yaml.safe_dump(MINIMAL))
    assert load_spec(str(path)).measure_from == "pad_exit"
    assert load_spec(str(path), in_force=True).measure_from == "gait_start"
    path.write_text(yaml.safe_dump({**MINIMAL, "measure_from": "pad_exit"}))
    assert load_spec(str(path), in_force=True).measure_from == "pad_exit"
    path.write_text(yaml.safe_dump({**MINIMAL, "measure_from": "head"}))
    with pytest.raises(SpecError, match=r"measure_from = 'head' is not allowed; expected one "
                                        r"of \['gait_start', 'pad_exit'\]"):
        load_spec(str(path))


def test_a_params_file_walking_backward_is_refused(monkeypatch):
    """A spec may not set direction, but the params file's gait_node might: the start line
    and the distances are along +x."""
    from dataclasses import replace

    from mt_sim_bridge.experiment import sweep
    build = sweep.build_stack

    def backward(trial):
        stack = build(trial)
        return replace(stack, gait=replace(stack.gait, direction=-1))

    monkeypatch.setattr(sweep, "build_stack", backward)
    with pytest.raises(ConfigError, match=r"gait default: direction = -1 \(the params file's "
                                          r"gait_node\) is not allowed; experiments measure "
                                          r"transport along \+x, direction 1"):
        check_stacks(parse_spec(MINIMAL))
