"""Block terrain: statistics, start pad, determinism, save/load, validation."""
import json
import math

import numpy as np
import pytest

from mt_robot.contract.paramfile import ConfigError
from mt_robot.tools.cli import main
from mt_sim_bridge.sim.config import SETTING, config_from_values
from mt_sim_bridge.sim.terrain import SettingError, Terrain, TerrainSpec

LARGE = dict(extent=(-2.0, 20.0, -5.0, 5.0), pad=(-1.0, 0.1, -0.2, 0.2))


@pytest.mark.parametrize("distribution", ["uniform", "normal"])
@pytest.mark.parametrize("rugosity", [0.17, 0.32])
def test_sample_rugosity_is_within_5_percent(rugosity, distribution):
    terrain = Terrain.generate(TerrainSpec(rugosity=rugosity, distribution=distribution,
                                           seed=11, **LARGE))
    assert terrain.spec.shape == (220, 100)
    assert terrain.measured_rugosity() == pytest.approx(rugosity, rel=0.05)
    off_pad = terrain.heights[~terrain.pad_mask]
    assert abs(off_pad.mean()) < 0.05 * rugosity * terrain.spec.block_size * 3


def test_uniform_heights_are_bounded_by_sqrt3_sigma():
    spec = TerrainSpec(rugosity=0.32, seed=2, **LARGE)
    heights = Terrain.generate(spec).heights
    bound = np.sqrt(3.0) * 0.32 * spec.block_size
    assert heights.max() <= bound and heights.min() >= -bound
    assert heights.max() > 0.95 * bound


def test_flat_terrain_and_flat_pad():
    assert not Terrain.generate(TerrainSpec(rugosity=0.0)).heights.any()
    terrain = Terrain.generate(TerrainSpec(rugosity=0.32, seed=4))
    assert not terrain.heights[terrain.pad_mask].any()
    assert terrain.heights[~terrain.pad_mask].all()
    assert terrain.height_at(0.0, 0.0) == 0.0 and terrain.height_at(-1.0, 0.25) == 0.0
    with pytest.raises(ValueError, match="outside"):
        terrain.height_at(100.0, 0.0)


def test_block_centres_match_heights_and_grid():
    terrain = Terrain.generate(TerrainSpec(rugosity=0.17, seed=5, extent=(-0.3, 0.5, -0.2, 0.2),
                                           pad=(-0.3, 0.1, -0.1, 0.1)))
    centres = terrain.block_centres()
    assert centres.shape == (8 * 4, 3)
    np.testing.assert_allclose(centres[0], [-0.25, -0.15, terrain.heights[0, 0]])
    for x, y, z in centres:
        assert terrain.height_at(x, y) == z


def test_same_spec_same_terrain_and_moving_the_pad_keeps_other_blocks():
    spec = TerrainSpec(rugosity=0.32, seed=9)
    assert Terrain.generate(spec) == Terrain.generate(spec)
    assert Terrain.generate(spec) != Terrain.generate(TerrainSpec(rugosity=0.32, seed=10))
    moved = Terrain.generate(TerrainSpec(rugosity=0.32, seed=9, pad=(-1.3, 0.5, -0.3, 0.3)))
    both_off_pad = ~Terrain.generate(spec).pad_mask & ~moved.pad_mask
    np.testing.assert_array_equal(Terrain.generate(spec).heights[both_off_pad],
                                  moved.heights[both_off_pad])


def test_save_and_load_round_trip_exactly(tmp_path):
    terrain = Terrain.generate(TerrainSpec(rugosity=0.32, distribution="normal", seed=7))
    path = tmp_path / "terrain.json"
    terrain.save(path)
    loaded = Terrain.load(path)
    assert loaded == terrain
    assert loaded.heights.tobytes() == terrain.heights.tobytes()
    assert json.loads(path.read_text())["spec"]["seed"] == 7


def test_load_rejects_bad_files(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        Terrain.load(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ConfigError, match="not valid JSON"):
        Terrain.load(bad)
    bad.write_text(json.dumps({"format": "something else"}))
    with pytest.raises(ConfigError, match="not a matter_transport.terrain"):
        Terrain.load(bad)
    document = json.loads(Terrain.generate(TerrainSpec()).to_json())
    document["heights"] = document["heights"][:-1]
    bad.write_text(json.dumps(document))
    with pytest.raises(ConfigError, match="shape"):
        Terrain.load(bad)



def test_a_terrain_file_that_is_not_utf8_text_is_refused_with_one_line(tmp_path):
    """A binary terrain_file used to end the bridge with a UnicodeDecodeError traceback
    (exit 1); now it is refused like any unreadable file, which the bridge turns into its
    one line and exit code 2."""
    binary = tmp_path / "terrain.png"
    binary.write_bytes(b"\x89PNG\r\n\x1a\n")
    message = f"terrain_file: {binary} is not UTF-8 text (byte 0x89 at offset 0)"
    for load in (lambda: Terrain.load(binary),
                 lambda: config_from_values({"terrain_file": str(binary)}).load_terrain()):
        with pytest.raises(ConfigError) as info:
            load()
        assert str(info.value) == message


@pytest.mark.parametrize("distribution", ["uniform", "normal"])
def test_negative_zero_rugosity_is_flat_ground(distribution):
    """R_g = -0.0 passes the ">= 0" check; it used to reach rng.uniform(0.0, -0.0), which
    refused its range (ValueError: high - low < 0). It is flat ground, R_g = 0, exactly."""
    flat = Terrain.generate(TerrainSpec(rugosity=0.0, distribution=distribution, seed=5))
    for spec in (TerrainSpec(rugosity=-0.0, distribution=distribution, seed=5),
                 config_from_values({"rugosity": -0.0, "terrain_seed": 5,
                                     "terrain_distribution": distribution}).terrain):
        terrain = Terrain.generate(spec)
        assert terrain == flat and terrain.heights.tobytes() == flat.heights.tobytes()
        assert math.copysign(1.0, terrain.spec.rugosity) == 1.0   # shown and saved as 0.0
        assert json.loads(terrain.to_json())["spec"]["rugosity"] == 0.0


@pytest.mark.parametrize("field, value, message", [
    ("rugosity", -0.1, "rugosity = -0.1"),
    ("block_size", 0.0, "block_size = 0.0"),
    ("distribution", "cauchy", "one of"),
    ("seed", -1, "seed = -1"),
    ("extent", (1.0, 2.0, -1.0, 1.0), "start point"),
    ("pad", (-5.0, 0.1, -0.2, 0.2), "inside extent"),
    ("pad", (0.1, 0.2, -0.2, 0.2), "start point"),
])
def test_invalid_specs_name_the_field(field, value, message):
    with pytest.raises(SettingError, match=message) as info:
        Terrain.generate(TerrainSpec(**{field: value}))
    assert info.value.name == field


def test_a_refused_box_is_shown_as_a_list_with_its_rule():
    with pytest.raises(SettingError) as info:
        TerrainSpec(pad=(-5.0, 0.1, -0.2, 0.2)).validate()
    assert str(info.value) == "pad = [-5.0, 0.1, -0.2, 0.2] is not allowed; expected inside " \
        "extent [-1.3, 4.8, -0.8, 0.8]"


@pytest.mark.parametrize("pad_end", [0.2, 0.3, 0.25])
def test_pad_ends_exactly_at_its_boundary(pad_end):
    """The default pad ends at x = 0.2 m: block edges are float sums (-1.3 + 15 * 0.1 is
    0.19999999999999996), and a block that only touches the pad's edge stays rough. A pad
    edge inside a block flattens that block."""
    terrain = Terrain.generate(TerrainSpec(rugosity=0.32, seed=3,
                                           pad=(-1.3, pad_end, -0.3, 0.3)))
    last_flat = {0.2: 0.15, 0.3: 0.25, 0.25: 0.25}[pad_end]   # centre of the last flat block
    assert terrain.height_at(last_flat, 0.0) == 0.0
    assert terrain.height_at(last_flat + 0.1, 0.0) != 0.0
    assert terrain.height_at(0.0, 0.25) == 0.0 and terrain.height_at(0.0, 0.35) != 0.0


@pytest.mark.parametrize("block_size", [0.05, 0.2])
def test_heights_scale_with_the_block_size(block_size):
    """sigma = R_g L: the measured rugosity is R_g whatever the block size L."""
    spec = TerrainSpec(rugosity=0.17, seed=11, block_size=block_size,
                       extent=(-2.0, 20.0, -5.0, 5.0), pad=(-1.0, 0.1, -0.2, 0.2))
    terrain = Terrain.generate(spec)
    assert terrain.measured_rugosity() == pytest.approx(0.17, rel=0.05)
    assert np.std(terrain.heights[~terrain.pad_mask]) == pytest.approx(0.17 * block_size,
                                                                       rel=0.05)


@pytest.mark.parametrize("option, value, shown, parameter", [
    ("--rugosity", "100", "100.0", "rugosity"),
    ("--rugosity", "-0.5", "-0.5", "rugosity"),
    ("--seed", "99999999999999999999999999", "99999999999999999999999999", "terrain_seed"),
    ("--seed", "-1", "-1", "terrain_seed"),
])
def test_sim_terrain_overrides_are_held_to_the_bridges_ranges(tmp_path, capsys, option,
                                                             value, shown, parameter):
    """`sim terrain --rugosity 100` (or a seed past 2**31 - 1) used to write a terrain the
    bridge would refuse as a parameter; now the option is refused, in the bridge's words."""
    output = tmp_path / "terrain.json"
    assert main(["sim", "terrain", "--output", str(output), option, value]) == 2
    assert capsys.readouterr().err == (f"sim terrain: {option} = {shown} is not allowed; expected "
                                       f"{SETTING[parameter].allowed()}\n")
    assert not output.exists()


def test_sim_terrain_help_states_the_override_ranges(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["sim", "terrain", "--help"])
    assert exit_info.value.code == 0
    text = " ".join(capsys.readouterr().out.split())   # argparse wraps the lines
    assert "--rugosity R override rugosity (a number from 0.0 to 2.0)" in text
    assert "--seed S override terrain_seed (an integer from 0 to 2147483647)" in text


def test_sim_terrain_with_negative_zero_rugosity_writes_flat_ground(tmp_path, capsys):
    output = tmp_path / "terrain.json"
    assert main(["sim", "terrain", "--output", str(output), "--rugosity", "-0.0"]) == 0
    assert "R_g 0 " in capsys.readouterr().out
    assert not Terrain.load(output).heights.any()
