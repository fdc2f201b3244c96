"""``matter-transport sim``: simulator tools.

Sub-commands::

    sim calibrate [--params FILE] [--n-modules N] [--periods K] [--output FILE]
    sim terrain [--params FILE] [--rugosity R] [--seed S] [--distribution D] --output FILE

``calibrate`` measures the thrust f(t), the drag gamma and v_open of the gait configured
in the params file (``gait_node`` section) for N modules, on flat ground in the world the
bridge would run (``sim_bridge_node`` section), and writes the calibration YAML the
transport model reads (``matter-transport model ... --calibration FILE``). ``terrain``
writes the terrain the bridge would build, for ``terrain_file`` (exact replays). Invalid
input: one line on stderr naming the option or parameter, the value and what is allowed,
exit code 2.
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import fields, replace
from pathlib import Path

from mt_robot.common.argtypes import integer
from mt_robot.contract.paramfile import ConfigError, SettingError
from mt_sim_bridge.sim.config import SETTING, read_params_file
from mt_sim_bridge.sim.terrain import Terrain

DEFAULT_CALIBRATION = "sim_calibration.yaml"
#: Each ``sim terrain`` override (a TerrainSpec field) -> the bridge parameter it overrides,
#: whose range it is held to: the terrain written is one the bridge would build.
TERRAIN_OVERRIDES = {"rugosity": "rugosity", "seed": "terrain_seed",
                     "distribution": "terrain_distribution"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="sim_command", required=True, metavar="COMMAND")
    calibrate = sub.add_parser(
        "calibrate", help="measure thrust f(t), drag gamma and v_open for the transport model",
        description="Measure, on flat ground, the thrust f(t) over one period (robot held "
                    "in place), the drag gamma (speed against opposing forces) and v_open "
                    "of the configured gait, and write the calibration YAML.")
    _params_option(calibrate)
    calibrate.add_argument("--n-modules", type=integer(1, 16), metavar="N",
                           help="override n_modules of the params file")
    calibrate.add_argument("--periods", type=integer(1, 20), default=2, metavar="K",
                           help="gait periods averaged per measurement (default 2)")
    calibrate.add_argument("--output", type=Path, default=Path(DEFAULT_CALIBRATION),
                           help=f"calibration file to write (default {DEFAULT_CALIBRATION})")
    calibrate.set_defaults(run=run_calibrate)
    terrain = sub.add_parser(
        "terrain", help="write the bridge's terrain to a file (for terrain_file)",
        description="Generate the terrain of the params file's sim_bridge_node section "
                    "(with the overrides given) and save it as JSON.")
    _params_option(terrain)
    for field, kind, metavar in (("rugosity", float, "R"), ("seed", int, "S"),
                                 ("distribution", str, "D")):
        setting = SETTING[TERRAIN_OVERRIDES[field]]
        terrain.add_argument(f"--{field}", type=kind, metavar=metavar,
                             help=f"override {setting.name} ({setting.allowed()})")
    terrain.add_argument("--output", type=Path, required=True, help="terrain file to write")
    terrain.set_defaults(run=run_terrain)


def run(args: argparse.Namespace) -> int:
    return args.run(args)


def run_calibrate(args: argparse.Namespace) -> int:
    from mt_gait.gait import GaitParams, check_gait_params
    from mt_robot.contract.description import load_robot
    from mt_robot.contract.paramfile import node_parameters
    from mt_sim_bridge.sim.calibrate import calibrate
    try:
        n_modules, robot_config, config = read_params_file(args.params)
        robot = load_robot(args.n_modules or n_modules, robot_config or None)
        gait_values = node_parameters(args.params, "gait_node")
        names = {f.name for f in fields(GaitParams)}
        params = replace(GaitParams(), **{k: v for k, v in gait_values.items() if k in names})
        check_gait_params(params, robot)
        command_rate = float(gait_values.get("rate_hz", config.command_rate))
        result = calibrate(robot, params, config.world, command_rate, periods=args.periods)
    except (ConfigError, ValueError, TypeError) as err:
        return _fail("calibrate", err)
    try:
        result.save(args.output)
    except OSError as err:
        return _fail("calibrate", f"--output: cannot write {args.output}: {err.strerror}")
    print(f"N = {robot.n_modules}, period {params.period:g} s: mean thrust "
          f"{result.mean_thrust:.4f} N, gamma {result.gamma:.4g} N s/m, v_open "
          f"{result.v_open:.5f} m/s ({result.to_dict()['v_open_body_lengths_per_cycle']:.4f} "
          f"body lengths per cycle); wrote {args.output}")
    if not (result.v_open > 0 and 0 < result.gamma < float("inf")):
        print("sim calibrate: warning: the gait does not walk forward against the opposing "
              "forces; the transport model needs gamma > 0 and v_open > 0", file=sys.stderr)
    return 0


def run_terrain(args: argparse.Namespace) -> int:
    overrides = {field: getattr(args, field) for field in TERRAIN_OVERRIDES
                 if getattr(args, field) is not None}
    try:
        for field, value in overrides.items():
            SETTING[TERRAIN_OVERRIDES[field]].rule().check(f"--{field}", value, SettingError)
        _, _, config = read_params_file(args.params)
        spec = replace(config.terrain, **overrides)
        terrain = Terrain.generate(spec)
        terrain.save(args.output)
    except ConfigError as err:
        return _fail("terrain", err)
    except OSError as err:
        return _fail("terrain", f"--output: cannot write {args.output}: {err.strerror}")
    nx, ny = spec.shape
    print(f"{nx} x {ny} blocks of {spec.block_size:g} m, R_g {spec.rugosity:g} "
          f"({spec.distribution}, seed {spec.seed}), measured R_g "
          f"{terrain.measured_rugosity():.4f}; wrote {args.output}")
    return 0


def _params_option(parser: argparse.ArgumentParser) -> None:
    from mt_robot.contract.paths import config_file
    parser.add_argument("--params", type=Path, default=config_file("matter_transport.yaml"),
                        help="params file (default: the installed config/matter_transport.yaml)")


def _fail(command: str, message) -> int:
    print(f"sim {command}: {message}", file=sys.stderr)
    return 2
