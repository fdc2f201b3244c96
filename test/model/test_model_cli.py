"""``matter-transport model`` and ``bench model``: parsing, output, files, every invalid input."""
import argparse
import csv
import json
import re

import matplotlib.image
import numpy as np
import pytest
from scipy import stats

from mt_robot.model import bench, cli
from mt_robot.model.calibration import ProfileFileError, load_calibration, load_thrust_csv
from mt_robot.model.profiles import TabulatedProfile
from mt_robot.model.transport import TransportModel, simulate
from mt_robot.tools.cli import main

CALIBRATION = """\
thrust:
  phase: [0.0, 0.25, 0.5, 0.75]
  force: [0.5, 1.5, 2.0, 0.5]
gamma: 3.0
v_open: 0.3
world: flat   # informational
"""


def parse(module, argv):
    parser = argparse.ArgumentParser(prog="matter-transport")
    module.add_arguments(parser)
    return parser.parse_args(argv)


def run(argv, module=cli):
    return module.run(parse(module, argv))


@pytest.fixture
def calibration(tmp_path):
    path = tmp_path / "calibration.yaml"
    path.write_text(CALIBRATION)
    return path


def test_simulate_prints_statistics(capsys):
    assert run(["simulate", "--n", "4", "--t", "3", "--b", "0.5", "--trials", "4000"]) == 0
    out = capsys.readouterr().out
    assert "N = 4 leg pairs, T = 3 bacs, b = 0.5, 4000 trials, seed 0" in out
    assert "theory (1 - b^N) C_s = 0.9375" in out and "D-hat" in out and "nominal 3 m" in out


def test_simulate_json_matches_the_library(capsys):
    assert run(["simulate", "--n", "3", "--t", "2", "--b", "0.4", "--trials", "5000", "--seed",
                "9", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    speeds = simulate(TransportModel(), 0.4, 3, 2, 5000, seed=9)
    assert data["speed"]["mean"] == pytest.approx(speeds.mean(), rel=1e-12)
    assert data["speed"]["theory_mean"] == pytest.approx(1 - 0.4 ** 3)
    assert data["model"]["v_open"] == 1.0 and data["n_legs"] == 3 and data["seed"] == 9


def test_simulate_uses_the_calibration_file_and_overrides(calibration, capsys):
    assert run(["simulate", "--n", "2", "--t", "1", "--b", "0.2", "--trials", "1000", "--json",
                "--calibration", str(calibration)]) == 0
    model = json.loads(capsys.readouterr().out)["model"]
    assert (model["gamma"], model["v_open"]) == (3.0, 0.3)
    assert model["c_s"] == pytest.approx(1.125 / 3.0)
    assert run(["simulate", "--n", "2", "--t", "1", "--b", "0.2", "--trials", "1000", "--json",
                "--calibration", str(calibration), "--gamma", "2", "--v-open", "0.5"]) == 0
    model = json.loads(capsys.readouterr().out)["model"]
    assert (model["gamma"], model["v_open"]) == (2.0, 0.5)


def test_simulate_reads_a_thrust_csv(tmp_path, capsys):
    path = tmp_path / "thrust.csv"
    path.write_text("# measured\nt/tau,f\n0.0,1.0\n0.5,3.0\n")
    assert run(["simulate", "--n", "1", "--t", "1", "--b", "0", "--trials", "1000", "--json",
                "--thrust-csv", str(path)]) == 0
    assert json.loads(capsys.readouterr().out)["model"]["c_s"] == pytest.approx(2.0)


def test_plan_prints_the_minimal_number_of_leg_pairs_and_the_bound(capsys):
    assert run(["plan", "--distance", "10", "--tolerance", "0.5", "--p0", "0.9", "--b", "0.5",
                "--ripple", "0"]) == 0
    out = capsys.readouterr().out
    assert "T = 10 bacs (k D = 10)" in out
    assert "minimal leg pairs (Monte Carlo, 20000 trials): N = 7" in out
    assert "= ceil(6.576) = 7 leg pairs; guaranteed" in out
    assert run(["plan", "--distance", "1", "--tolerance", "0.2", "--p0", "0.9", "--b", "0.9",
                "--max-legs", "4", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["minimal_legs"] is None and data["searched_up_to"] == 4
    assert data["bound_guaranteed"] is False


def test_fig3_writes_every_panel_with_its_data(tmp_path, capsys):
    assert run(["fig3", "--out", str(tmp_path / "fig3"), "--trials", "400"]) == 0
    written = capsys.readouterr().out.split()
    names = {"fig3e", "fig3f", "fig3g", "fig3h", "fig3_mean"}
    assert {p.rsplit("/", 1)[-1] for p in written} == {f"{n}.{e}" for n in names
                                                       for e in ("png", "csv")}
    for name in names:
        image = matplotlib.image.imread(tmp_path / "fig3" / f"{name}.png")
        assert image.shape[0] > 200 and image.shape[1] > 300
        with open(tmp_path / "fig3" / f"{name}.csv") as handle:
            rows = list(csv.reader(handle))
        assert len(rows) > 5 and all(len(row) == len(rows[0]) for row in rows)
    with open(tmp_path / "fig3" / "fig3g.csv") as handle:
        g = list(csv.DictReader(handle))
    assert {row["tolerance_strides"] for row in g} == {"0.6", "0.2"}
    assert float(g[0]["theory"]) == pytest.approx(0.5)  # 1 - b at N = 1


def test_load_calibration_returns_profile_gamma_v_open(calibration):
    profile, gamma, v_open = load_calibration(calibration)
    assert isinstance(profile, TabulatedProfile)
    assert (gamma, v_open) == (3.0, 0.3) and profile.mean == pytest.approx(1.125)
    assert np.allclose(profile.phase, [0, 0.25, 0.5, 0.75])


@pytest.mark.parametrize("text,message", [
    ("thrust: {phase: [0, 0.5], force: [1, 1]}\ngamma: 1\n", "missing key(s) v_open"),
    ("thrust: [1, 2]\ngamma: 1\nv_open: 1\n", "thrust must be a mapping"),
    ("thrust: {phase: [0, 1.2], force: [1, 1]}\ngamma: 1\nv_open: 1\n", "strictly increasing"),
    ("thrust: {phase: [0, 0.5], force: [1]}\ngamma: 1\nv_open: 1\n", "same length"),
    ("thrust: {phase: [0, 0.5], force: [a, b]}\ngamma: 1\nv_open: 1\n", "thrust profile"),
    ("thrust: {phase: [0, 0.5], force: [1, 1]}\ngamma: -2\nv_open: 1\n",
     "gamma = -2 is not allowed"),
    ("thrust: {phase: [0, 0.5], force: [1, 1]}\ngamma: 1\nv_open: fast\n",
     "v_open = 'fast' is not allowed"),
    ("[1, 2", "not valid YAML"),
    ("- 1\n- 2\n", "expected a mapping"),
    ("thrust: {phase: [0, 0.5], force: [1, 1]}\ngamma: 1.0e-300\nv_open: 1\n",
     "gamma = 1e-300 is not allowed; expected a number from 1e-30 to 1e+30 N s/m"),
    ("thrust: {phase: [0, 0.5], force: [1, 1]}\ngamma: 1\nv_open: 1.0e+300\n",
     "v_open = 1e+300 is not allowed; expected a number from 1e-30 to 1e+30 m/s"),
    ("thrust: {phase: [0, 0.5], force: [1.0e+308, 1]}\ngamma: 1\nv_open: 1\n",
     "force[0] = 1e+308 is not allowed; expected a number from -1e+30 to 1e+30 N"),
])
def test_unusable_calibration_files_are_rejected(tmp_path, capsys, text, message):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ProfileFileError, match=None) as error:
        load_calibration(path)
    assert message in str(error.value) and str(path) in str(error.value)
    assert run(["simulate", "--n", "1", "--t", "1", "--b", "0.5", "--calibration",
                str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("matter-transport model: --calibration: ")
    assert message in err[0]


@pytest.mark.parametrize("text,message", [
    ("phase,force\n", "at least one sample"),
    ("time,f\n0,1\n", "no column named t/tau or phase"),
    ("t/tau,value\n0,1\n", "no column named f or force"),
    ("t/tau,f\n0,x\n", "every row needs numbers"),
    ("t/tau,f\n0.5,1\n0.2,1\n", "strictly increasing"),
    ("t/tau,f\n0,1e308\n0.5,1\n", "force[0] = 1e+308 is not allowed; expected a number "
                                   "from -1e+30 to 1e+30 N"),
    ("t/tau,f\n0,1e-300\n0.5,1e-300\n", "the mean thrust over a bac = 1e-300 is not "
                                         "allowed; expected a number from 1e-30 to 1e+30 N"),
])
def test_unusable_thrust_csv_files_are_rejected(tmp_path, capsys, text, message):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(ProfileFileError) as error:
        load_thrust_csv(path)
    assert message in str(error.value)
    assert run(["plan", "--distance", "1", "--tolerance", "1", "--p0", "0.5", "--b", "0.5",
                "--thrust-csv", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--thrust-csv" in err[0] and message in err[0]


def test_an_unwritable_output_directory_is_rejected(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert run(["fig3", "--out", str(blocker / "fig3"), "--trials", "10"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("matter-transport model fig3: --out: ")


def test_a_missing_file_is_rejected(tmp_path, capsys):
    assert run(["fig3", "--out", str(tmp_path), "--calibration", str(tmp_path / "none.yaml")]) == 2
    assert "cannot be read" in capsys.readouterr().err


@pytest.mark.parametrize("option", ["--calibration", "--thrust-csv"])
def test_a_file_that_is_not_utf8_text_is_rejected_with_one_line(tmp_path, capsys, option):
    path = tmp_path / "latin-1.txt"
    path.write_bytes("# thrust in \u00b5N\n".encode("latin-1"))  # the micro sign is 0xb5
    assert main(["model", *SIMULATE, option, str(path)]) == 2
    assert capsys.readouterr().err == (f"matter-transport model: {option}: {path}: not UTF-8 "
                                       f"text (byte 0xb5 at offset 12)\n")


SIMULATE = ["simulate", "--n", "2", "--t", "2", "--b", "0.5"]
PLAN = ["plan", "--distance", "1", "--tolerance", "0.5", "--p0", "0.9", "--b", "0.5"]


def replace(argv, option, value):
    argv = list(argv)
    argv[argv.index(option) + 1] = value
    return argv


@pytest.mark.parametrize("argv,option,value,allowed", [
    (replace(SIMULATE, "--n", "0"), "--n", "0", "an integer >= 1"),
    (replace(SIMULATE, "--n", "2.5"), "--n", "2.5", "an integer >= 1"),
    (replace(SIMULATE, "--t", "-1"), "--t", "-1", "an integer >= 1"),
    (replace(SIMULATE, "--b", "1"), "--b", "1", "a number in [0, 1)"),
    (replace(SIMULATE, "--b", "-0.1"), "--b", "-0.1", "a number in [0, 1)"),
    (replace(SIMULATE, "--b", "nan"), "--b", "nan", "a number in [0, 1)"),
    (replace(SIMULATE, "--b", "half"), "--b", "half", "a number in [0, 1)"),
    (SIMULATE + ["--trials", "0"], "--trials", "0", "an integer >= 1"),
    (SIMULATE + ["--seed", "-3"], "--seed", "-3", "an integer >= 0"),
    (SIMULATE + ["--gamma", "0"], "--gamma", "0", "a number from 1e-30 to 1e+30 N s/m"),
    (SIMULATE + ["--v-open", "-1"], "--v-open", "-1", "a number from 1e-30 to 1e+30 m/s"),
    (SIMULATE + ["--tau", "inf"], "--tau", "inf", "a number from 1e-30 to 1e+30 s"),
    (SIMULATE + ["--ripple", "1.5"], "--ripple", "1.5", "a number from 0 to 1"),
    (replace(PLAN, "--p0", "1"), "--p0", "1", "a number in (0, 1)"),
    (replace(PLAN, "--p0", "0"), "--p0", "0", "a number in (0, 1)"),
    (replace(PLAN, "--distance", "0"), "--distance", "0", "a number from 1e-30 to 1e+30 m"),
    (replace(PLAN, "--tolerance", "-0.5"), "--tolerance", "-0.5",
     "a number from 1e-30 to 1e+30 m"),
    (replace(PLAN, "--b", "1.5"), "--b", "1.5", "a number in [0, 1)"),
    (PLAN + ["--max-legs", "0"], "--max-legs", "0", "an integer >= 1"),
    (["fig3", "--out", "x", "--b", "2"], "--b", "2", "a number in [0, 1)"),
])
def test_every_invalid_option_is_rejected_with_its_message(capsys, argv, option, value,
                                                           allowed):
    with pytest.raises(SystemExit) as exit_:
        parse(cli, argv)
    assert exit_.value.code == 2
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert last.endswith(f"argument {option}: '{value}' is not allowed; expected {allowed}")


@pytest.mark.parametrize("argv, option, value, allowed", [
    (replace(PLAN, "--distance", "1e308"), "--distance", "1e308", "1e+30 m"),
    (PLAN + ["--v-open", "1e-200", "--tau", "1e-200"], "--v-open", "1e-200", "1e+30 m/s"),
    (PLAN + ["--tau", "1e-200"], "--tau", "1e-200", "1e+30 s"),
    (SIMULATE + ["--gamma", "1e-310"], "--gamma", "1e-310", "1e+30 N s/m"),
    (replace(PLAN, "--tolerance", "1e31"), "--tolerance", "1e31", "1e+30 m"),
])
def test_values_past_the_models_scale_are_refused_with_one_line(capsys, argv, option, value,
                                                                allowed):
    with pytest.raises(SystemExit) as exit_:
        main(["model", *argv])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert err.splitlines()[-1] == (f"matter-transport model {argv[0]}: error: argument "
                                    f"{option}: '{value}' is not allowed; expected a number "
                                    f"from 1e-30 to {allowed}")
    assert "Traceback" not in err


def test_calibration_and_thrust_csv_are_exclusive(capsys):
    with pytest.raises(SystemExit) as exit_:
        parse(cli, SIMULATE + ["--calibration", "a.yaml", "--thrust-csv", "b.csv"])
    assert exit_.value.code == 2
    assert "not allowed with argument --calibration" in capsys.readouterr().err


def test_required_options_are_required(capsys):
    with pytest.raises(SystemExit):
        parse(cli, ["simulate", "--n", "2", "--t", "2"])
    assert "--b" in capsys.readouterr().err


def test_loop_reference_simulates_the_same_model():
    model = TransportModel()
    loop = np.array(bench.loop_simulate(model, 0.5, 2, 3, 6_000, seed=1))
    fast = simulate(model, 0.5, 2, 3, 30_000, seed=1)
    assert stats.ks_2samp(loop, fast).pvalue > 1e-3
    assert abs(np.mean(loop == 0) - 0.25 ** 3) < 0.005


@pytest.mark.parametrize("argv, message", [
    (["--n", "5000"], "--n = 5000 is not allowed; expected an integer from 1 to 4096"),
    (["--trials", "100000000"],
     "--trials = 100000000 is not allowed; expected at most 10,000,000 values kept by one run"),
    (["--t", "1000000000"], "--n x --t = 16 x 1000000000 is not allowed; expected at most "
                            "4,194,304 contacts in one trial"),
    (["--trials", "100", "--loop-trials", "100000000"], "--loop-trials = 100000000 is not "
                                                        "allowed; expected at most 10,000,000 "
                                                        "values kept by one run"),
])
def test_bench_refuses_sizes_past_the_limits_with_one_line(capsys, argv, message):
    assert main(["bench", "model", *argv]) == 2
    captured = capsys.readouterr()
    assert captured.err == f"matter-transport bench model: {message}\n"
    assert captured.out == ""


def test_bench_prints_both_times_and_the_ratio(capsys):
    assert run(["--trials", "20000", "--loop-trials", "200", "--repeats", "1"], bench) == 0
    out = capsys.readouterr().out
    for text in ("vectorized:  median", "python loop: median", "same model"):
        assert text in out
    assert re.search(r"^vectorized wall time: [\d.]+ s \(target <= 2 s\): (met|missed)$", out,
                     re.MULTILINE)
    assert re.search(r"^speed-up in wall time: \d+ x \(\d+ x in CPU time; target >= 50 x\): "
                     r"(met|missed)$", out, re.MULTILINE)


@pytest.mark.parametrize("argv, message", [
    (["simulate", "--n", "3", "--t", "1000000000", "--b", "0.5"],
     "simulate: --n x --t = 3 x 1000000000 is not allowed; expected at most 4,194,304 "
     "contacts in one trial"),
    (["simulate", "--n", "1000000000", "--t", "10", "--b", "0.5"],
     "simulate: --n = 1000000000 is not allowed; expected an integer from 1 to 4096"),
    (["simulate", "--n", "3", "--t", "10", "--b", "0.5", "--trials", "1000000000"],
     "simulate: --trials = 1000000000 is not allowed; expected at most 10,000,000 values "
     "kept by one run"),
    (["simulate", "--n", "4000", "--t", "1100", "--b", "0.5", "--trials", "1000000"],
     "simulate: --n x --t = 4000 x 1100 is not allowed"),
    (["simulate", "--n", "1000", "--t", "4000", "--b", "0.5", "--trials", "1000000"],
     "simulate: --n x --t x --trials = 4e+12 is not allowed; expected at most 1e+12 "
     "contacts in one run"),
    (["plan", "--distance", "1e9", "--tolerance", "0.1", "--p0", "0.9", "--b", "0.5"],
     "plan: N x T (the bacs of --distance 1e+09) = 1 x 1000000000 is not allowed"),
    (["plan", "--distance", "1", "--tolerance", "0.1", "--p0", "0.9", "--b", "0.5",
      "--max-legs", "1000000000"],
     "plan: --max-legs = 1000000000 is not allowed; expected an integer from 1 to 4096"),
])
def test_sizes_past_the_limits_are_refused_with_one_line(capsys, argv, message):
    assert run(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"matter-transport model {message}") and err.count("\n") == 1


def test_the_library_refuses_the_same_sizes():
    with pytest.raises(ValueError, match="n_legs x n_periods = 3 x 1000000000 is not allowed"):
        simulate(TransportModel(), 0.5, 3, 10**9, 1)


def test_long_runs_show_progress(monkeypatch, capsys):
    monkeypatch.setattr(cli, "PROGRESS_MIN_CONTACTS", 1000)
    assert run(["simulate", "--n", "4", "--t", "10", "--b", "0.5", "--trials", "20000"]) == 0
    assert "simulate:   0%" in capsys.readouterr().err  # tqdm on stderr
    assert run(["plan", "--distance", "4", "--tolerance", "0.5", "--p0", "0.9", "--b", "0.5",
                "--trials", "20000"]) == 0
    assert "plan, N <= 8:   0%" in capsys.readouterr().err


def test_the_search_stops_at_the_size_limits(monkeypatch):
    from mt_robot.model import quantities
    monkeypatch.setattr(quantities, "MAX_TRIAL_CONTACTS", 40)
    found = quantities.minimal_legs(TransportModel(), 0.9, 10.0, 0.01, 0.99, 100,
                                    max_legs=256)
    assert found.periods == 10 and found.searched == 4 and found.legs is None


def test_fig3_past_the_limits_is_refused_with_one_line(tmp_path, capsys):
    assert run(["fig3", "--out", str(tmp_path / "fig3"), "--trials", "1000000000"]) == 2
    err = capsys.readouterr().err
    assert err == ("matter-transport model fig3: panel E: 10 x --trials = 10000000000 is not "
                   "allowed; expected at most 10,000,000 values kept by one run\n")


def test_fig3_refuses_a_size_of_any_panel_before_it_writes_one(tmp_path, capsys):
    # small enough for panel E (10 x --trials values), too large for F (--trials x 30 bacs)
    out = tmp_path / "fig3"
    assert run(["fig3", "--out", str(out), "--trials", "333334"]) == 2
    captured = capsys.readouterr()
    assert captured.err == ("matter-transport model fig3: panel F: --trials x T = 10000020 is "
                            "not allowed; expected at most 10,000,000 values kept by one run\n")
    assert captured.out == "" and not out.exists()


def test_fig3_does_not_pass_off_a_failing_panel_as_a_refusal(tmp_path, monkeypatch):
    from mt_robot.model import figures

    def broken(model, settings, out):
        raise ValueError("a bug in panel G")
    monkeypatch.setitem(figures.PANELS, "G", broken)
    with pytest.raises(ValueError, match="a bug in panel G"):
        run(["fig3", "--out", str(tmp_path / "fig3"), "--trials", "10"])


def test_fig3_names_the_file_in_the_way_and_writes_no_panel(tmp_path, capsys):
    out = tmp_path / "f3b"
    (out / "fig3g.png").mkdir(parents=True)
    assert run(["fig3", "--out", str(out), "--trials", "10"]) == 2
    captured = capsys.readouterr()
    assert captured.err == (f"matter-transport model fig3: --out: {out / 'fig3g.png'}: cannot "
                            "be written (a folder of that name is in the way)\n")
    assert captured.out == "" and [p.name for p in out.iterdir()] == ["fig3g.png"]


def test_fig3_that_fails_leaves_the_earlier_panels_as_they_were(tmp_path, monkeypatch):
    from mt_robot.model import figures
    out = tmp_path / "fig3"
    assert run(["fig3", "--out", str(out), "--trials", "10"]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def broken(model, settings, out):
        raise ValueError("a bug in panel G")
    monkeypatch.setitem(figures.PANELS, "G", broken)
    with pytest.raises(ValueError, match="a bug in panel G"):
        run(["fig3", "--out", str(out), "--trials", "20"])
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    with pytest.raises(ValueError, match="a bug in panel G"):
        run(["fig3", "--out", str(tmp_path / "new"), "--trials", "10"])
    assert not (tmp_path / "new").exists()


def test_fig3_refuses_an_empty_out(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exit_info:
        main(["model", "fig3", "--out", "", "--trials", "10"])
    assert exit_info.value.code == 2
    assert capsys.readouterr().err.splitlines()[-1] == (
        "matter-transport model fig3: error: argument --out: '' is not allowed; expected a "
        "folder path that is not empty")
    assert list(tmp_path.iterdir()) == []
