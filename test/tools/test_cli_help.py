"""matter-transport's top-level help: each command's line says what it holds."""
import argparse
import re

from mt_robot.tools import cli


def subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    """``parser``'s sub-commands by name."""
    [action] = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return action.choices


def test_the_sim_help_line_names_every_sim_command():
    """`sim terrain` was missing from the line `matter-transport --help` shows for `sim`."""
    sim = subcommands(cli.build_parser(["sim"]))["sim"]
    _, line = cli.COMMANDS["sim"]
    assert list(subcommands(sim)) == ["calibrate", "terrain"]
    for command in subcommands(sim):
        assert re.search(rf"\b{command}\b", line), (command, line)
