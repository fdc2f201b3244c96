"""`matter-transport sim calibrate` and `sim terrain`: figures, files, errors."""
import math

import numpy as np
import pytest
import yaml

from mt_gait.gait import GaitParams
from mt_robot.model.calibration import load_calibration
from mt_robot.tools.cli import main as cli
from mt_robot.contract.description import load_robot
from mt_sim_bridge.sim.calibrate import calibrate
from mt_sim_bridge.sim.terrain import Terrain
from mt_sim_bridge.sim.world import WorldSettings

WALKING = GaitParams(period=1.0, leg_phase_offset=math.pi)


@pytest.fixture(scope="module")
def result():
    return calibrate(load_robot(3), WALKING, WorldSettings(), command_rate=100.0, periods=1)


def free_walking_speed(n_modules: int, params: GaitParams) -> float:
    """Forward speed over the second period on flat ground, measured here without the
    calibration code: what v_open must be."""
    from mt_gait.gait import Gait
    from mt_sim_bridge.sim.gait_driver import GaitDriver
    from mt_sim_bridge.sim.terrain import TerrainSpec
    from mt_sim_bridge.sim.world import World
    robot = load_robot(n_modules)
    with World(robot, Terrain.generate(TerrainSpec()), WorldSettings()) as world:
        driver = GaitDriver(world, Gait(robot, params), 100.0)
        driver.run(params.period)
        x0 = world.base_state().position[0]
        driver.run(params.period)
        return (world.base_state().position[0] - x0) / params.period


def test_thrust_over_one_period_and_consistent_drag(result):
    assert result.phase.shape == result.thrust.shape == (100,)
    assert result.phase[0] == 0.0 and result.phase[-1] < 1.0
    assert result.mean_thrust > 0.1                       # a forward gait pushes forward
    assert result.thrust.max() > result.mean_thrust > result.thrust.min()
    assert result.v_open > 0 and 0 < result.gamma < math.inf
    np.testing.assert_allclose(result.drag_forces, [0.0, result.mean_thrust / 3,
                                                    2 * result.mean_thrust / 3])
    assert np.all(np.diff(result.drag_speeds) < 0)         # opposing forces slow it down
    assert result.v_open == pytest.approx(free_walking_speed(3, WALKING), rel=1e-9)


def test_module_thrusts_add_up_to_the_pinned_thrust(result):
    """The ground's x force on each module's feet: together the force the pin holds, on
    average (the pin also carries the body's inertia, sample by sample)."""
    assert result.module_thrust.shape == (3, 100)
    total = result.module_thrust.sum(axis=0)
    assert total.mean() == pytest.approx(result.mean_thrust, rel=0.05)
    assert np.corrcoef(total, result.thrust)[0, 1] > 0.5
    # the profile is the modules' thrust aligned by their delay: its mean is theirs
    assert result.module_profile.mean() == pytest.approx(result.module_thrust.mean())


def test_calibration_file_is_what_the_transport_model_reads(result, tmp_path):
    path = tmp_path / "calibration.yaml"
    result.save(path)
    profile, gamma, v_open = load_calibration(path)
    assert (gamma, v_open) == (result.gamma, result.v_open)
    document = yaml.safe_load(path.read_text())
    assert document["n_modules"] == 3 and document["period"] == 1.0
    assert document["gait"]["leg_phase_offset"] == math.pi
    assert document["mean_thrust"] == pytest.approx(profile.mean, rel=0.05)
    assert len(document["module_thrust"]["force"]) == 3
    assert len(document["module_thrust"]["profile"]) == 100


def test_cli_calibrate_writes_the_file(tmp_path, capsys):
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({
        "/**": {"ros__parameters": {"n_modules": 4}},
        "gait_node": {"ros__parameters": {"rate_hz": 100.0, "period": 1.0,
                                          "leg_phase_offset": math.pi}},
        "sim_bridge_node": {"ros__parameters": {"friction": 0.8}}}))
    output = tmp_path / "out.yaml"
    assert cli(["sim", "calibrate", "--params", str(params), "--n-modules", "1",
                "--periods", "1", "--output", str(output)]) == 0
    document = yaml.safe_load(output.read_text())
    assert document["n_modules"] == 1 and document["world"]["friction"] == 0.8
    assert "wrote" in capsys.readouterr().out


def test_cli_errors_name_what_is_wrong(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"sim_bridge_node": {"ros__parameters": {"pacing": "x"}}}))
    assert cli(["sim", "calibrate", "--params", str(bad)]) == 2
    err = capsys.readouterr().err   # each command names itself, as bag info and the others
    assert err.startswith("sim calibrate: ") and "pacing = 'x' is not allowed" in err
    with pytest.raises(SystemExit) as exit_info:
        cli(["sim", "calibrate", "--periods", "0"])
    assert exit_info.value.code == 2
    assert "--periods: '0' is not allowed" in capsys.readouterr().err
    assert cli(["sim", "terrain", "--rugosity", "-1", "--output", str(tmp_path / "t")]) == 2
    assert capsys.readouterr().err.startswith(
        "sim terrain: --rugosity = -1.0 is not allowed; expected")


def test_a_period_of_no_whole_number_of_commands_is_refused(tmp_path, capsys):
    """The thrust is sampled once a command period: at 100 Hz a period of 0.205 s failed in
    a reshape, and one of 0.215 s was taken as 22 samples, 0.22 s."""
    with pytest.raises(ValueError, match=r"period: 0.205 s is not a whole number of "
                                         r"command periods \(0.01 s at 100 Hz\)"):
        calibrate(load_robot(1), GaitParams(period=0.205), WorldSettings())
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"gait_node": {"ros__parameters": {"period": 0.215}}}))
    assert cli(["sim", "calibrate", "--params", str(params), "--n-modules", "1",
                "--output", str(tmp_path / "out.yaml")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "period: 0.215 s is not a whole number" in err


def test_cli_terrain_saves_what_the_bridge_would_build(tmp_path):
    output = tmp_path / "terrain.json"
    assert cli(["sim", "terrain", "--rugosity", "0.32", "--seed", "8", "--output",
                str(output)]) == 0
    terrain = Terrain.load(output)
    assert terrain.spec.rugosity == 0.32 and terrain.spec.seed == 8
    assert terrain == Terrain.generate(terrain.spec)


@pytest.fixture(scope="module")
def short_and_long():
    """One module's thrust over a period (the modules' f_i aligned by their delay) for
    N = 4 and N = 8, one calibration period each."""
    return tuple(calibrate(load_robot(n), GaitParams(), WorldSettings(), command_rate=100.0,
                           periods=1).module_profile for n in (4, 8))


def test_one_module_pushes_about_as_hard_whatever_n(short_and_long):
    """With a fixed phase lag every module makes the same motion, delayed: its mean thrust
    is about the same for a short and a long robot (docs/sim.md, "Thrust per module")."""
    a, b = short_and_long
    assert b.mean() == pytest.approx(a.mean(), rel=0.3)    # measured: 2.68 and 3.22 N


@pytest.mark.xfail(strict=True, raises=AssertionError,
                   reason="known discrepancy (docs/sim.md, 'Thrust per module'): with the "
                          "pin's force at base_link the profiles of N = 4 and 8 correlate 0.35")
def test_one_module_pushes_alike_whatever_n(short_and_long):
    """Every module should also push with the same shape whatever N, as the paper's robots
    do: the aligned profiles should correlate well above the modules' plain mean (0.30
    unaligned; 0.71 aligned while the pin's force acted at the world origin, until
    2026-12-25)."""
    a, b = short_and_long
    assert np.corrcoef(a, b)[0, 1] > 0.6
