"""``matter-transport``: the stack's command-line tool.

Each command lives in its own module that provides ``add_arguments(parser)`` and
``run(args) -> int``. Only the module of the command being run is imported, so every
command starts fast and the help of one does not depend on the others' dependencies
(rclpy, pybullet, scipy).
"""
from __future__ import annotations

import argparse
import importlib
import os
import sys

#: command -> (module, one-line help), or a nested table for command groups.
COMMANDS = {
    "bringup": ("mt_robot.tools.bringup", "start the stack's nodes as separate processes"),
    "model": ("mt_robot.model.cli", "the matter-transport model: simulate, plan, Figure 3"),
    "sim": ("mt_sim_bridge.sim.cli",
            "simulator tools: calibrate (thrust, drag and v_open), terrain (to a file)"),
    "bag": ("mt_robot.bag.cli", "inspect and recover recorded MCAP bags"),
    "analyze": ("mt_robot.analysis.cli", "extract the bacs of a bag and compare with the model"),
    "experiment": {
        "run": ("mt_sim_bridge.experiment.run_cli", "run a sweep of simulated trials from a spec"),
        "report": ("mt_sim_bridge.experiment.report_cli",
                   "figures and tables of a sweep beside the transport model"),
    },
    "bench": {
        "gait": ("mt_gait.bench", "gait node timing beside a bare sleep loop"),
        "model": ("mt_robot.model.bench", "Monte Carlo model throughput beside a Python loop"),
        "sim": ("mt_sim_bridge.standins.bench_sim", "bridge stepping rate beside raw pybullet"),
        "can": ("mt_sim_bridge.standins.bench_can", "CAN codec and driver cycle beside raw python-can"),
        "record": ("mt_robot.bag.bench", "recorder throughput beside a bare writer"),
        "analyze": ("mt_robot.analysis.bench", "analysis throughput beside raw decoding"),
        "experiment": ("mt_sim_bridge.experiment.bench",
                       "in-process trial rate beside raw stepping, 1 and 2 jobs"),
    },
}


def add_commands(parser: argparse.ArgumentParser, table: dict, argv: list[str],
                 dest: str = "command") -> None:
    """Add ``table``'s commands to ``parser``; import the one named first in ``argv``."""
    sub = parser.add_subparsers(dest=dest, required=True, metavar="COMMAND")
    chosen = next((arg for arg in argv if not arg.startswith("-")), None)
    for name, entry in table.items():
        if isinstance(entry, dict):
            group = sub.add_parser(name, help=f"{name} commands: {', '.join(entry)}")
            if name == chosen:
                add_commands(group, entry, argv[argv.index(name) + 1:], dest=f"{name}_command")
            continue
        module_name, text = entry
        command = sub.add_parser(name, help=text, description=text)
        if name == chosen:
            module = importlib.import_module(module_name)
            module.add_arguments(command)
            command.set_defaults(run=module.run)


def build_parser(argv: list[str]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="matter-transport",
        description="Multi-legged matter transport: bring-up, simulation, bags, analysis, "
                    "the transport model and benchmarks.")
    add_commands(parser, COMMANDS, argv)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = build_parser(argv).parse_args(argv)
    try:
        code = args.run(args)
        sys.stdout.flush()
    except BrokenPipeError:
        # The reader went away (`... | head -1`): stop quietly, as the Python docs' note on
        # SIGPIPE says, pointing stdout at devnull so the exit-time flush cannot fail again.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    return code


if __name__ == "__main__":
    raise SystemExit(main())
