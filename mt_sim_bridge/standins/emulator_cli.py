"""``actuator_emulator``: a robot's emulated MIT-mode actuators as a process of their own.

It reads the same params file as ``can_driver_node`` (``n_modules``, ``robot_config``,
``reply_id`` and the ``buses.<name>`` blocks of the ``can_driver_node`` section), so the
driver in one process and the actuators in another meet on the same buses: SocketCAN
(``vcan0`` on a machine that has it) or ``udp_multicast``. With ``--plant world`` the
actuators move the simulated robot of the pybullet bridge (terrain and physics from the
file's ``sim_bridge_node`` section) instead of each its own inertia. Runs until Ctrl-C or
SIGTERM.
"""
from __future__ import annotations

import argparse
import signal
import sys
import threading
from pathlib import Path

from mt_robot.can.bus import BusOpenError, bus_config, bus_names, open_bus
from mt_robot.can.driver import check_reply_id
from mt_sim_bridge.standins.emulator import RobotEmulator
from mt_robot.common.argtypes import from_rule
from mt_robot.contract.description import MAX_MODULES, MIN_MODULES, N_MODULES, load_robot
from mt_robot.contract.paramfile import ConfigError, node_parameters
from mt_robot.contract.paths import config_file

NAME = "actuator_emulator"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=NAME, description=__doc__.splitlines()[0])
    parser.add_argument("--params", type=Path, default=None,
                        help="params file (default: the installed config/matter_transport.yaml)")
    parser.add_argument("--n-modules", type=from_rule(N_MODULES, int), default=None,
                        metavar="N", help="override n_modules of the params file "
                        f"({MIN_MODULES}..{MAX_MODULES})")
    parser.add_argument("--reply-length", type=int, choices=(6, 8), default=8,
                        help="reply bytes: 8 with temperature and error code (default), 6")
    parser.add_argument("--plant", choices=("servo", "world"), default="servo",
                        help="what the motors move: each its own servo inertia (default), "
                             "or the pybullet world of the sim_bridge_node section")
    return parser


def open_plant(kind: str, params: Path, robot):
    """The plant behind the emulated motors: None (the emulator's own servo plant) or
    the pybullet world (imported only when asked for: it needs pybullet)."""
    if kind == "servo":
        return None
    from mt_sim_bridge.standins.world_plant import WorldPlant
    return WorldPlant.from_params_file(params, robot)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    params = args.params or config_file("matter_transport.yaml")
    buses, plant = {}, None
    try:
        values = node_parameters(params, "can_driver_node")
        n_modules = values.get("n_modules", 6) if args.n_modules is None else args.n_modules
        robot = load_robot(n_modules, values.get("robot_config") or None)
        reply_id = check_reply_id(robot.joints, values.get("reply_id", 0))
        plant = open_plant(args.plant, params, robot)
        for name in bus_names(robot.joints):
            buses[name] = open_bus(bus_config(name, values.get("buses", {}).get(name, {})))
        emulator = RobotEmulator(robot.joints, buses, plant=plant,
                                 reply_id=reply_id,
                                 reply_length=args.reply_length)
    except (ConfigError, BusOpenError) as err:
        print(f"{NAME}: {err}", file=sys.stderr)
        close(buses, plant)
        return 2
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    print(f"{NAME}: {len(robot.joints)} actuators on {', '.join(buses)}, moving "
          f"{'the simulated robot' if plant else 'their own servo inertias'}", flush=True)
    with emulator:
        stop.wait()
    if plant is not None and plant.late_calls:   # the machine did not keep the world on time
        from mt_sim_bridge.standins.world_plant import LATE_TIME
        print(f"{NAME}: the world was called late {plant.late_calls} times (more than "
              f"{1000 * LATE_TIME:g} ms of it owed), {plant.skipped:.3f} s of it skipped",
              flush=True)
    close(buses, plant)
    return 0


def close(buses: dict, plant) -> None:
    for bus in buses.values():
        bus.shutdown()
    if plant is not None:
        plant.close()


if __name__ == "__main__":
    raise SystemExit(main())
