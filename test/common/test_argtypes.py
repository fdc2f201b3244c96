"""The argparse types (mt_robot.common.argtypes): one line naming option, value and range."""
import argparse
from pathlib import Path

import pytest

from mt_robot.common import argtypes, checks


def parser_with(option: str, kind) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="tool")
    parser.add_argument(option, type=kind)
    return parser


def refused(capsys, parser: argparse.ArgumentParser, argv: list[str]) -> str:
    """The one stderr line argparse ends with, after checking it exits with code 2."""
    with pytest.raises(SystemExit) as exit_:
        parser.parse_args(argv)
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err.strip().splitlines()[-1]


@pytest.mark.parametrize("kind, text, allowed", [
    (argtypes.integer(1), "0", "an integer >= 1"),
    (argtypes.integer(1), "2.5", "an integer >= 1"),
    (argtypes.integer(1), "many", "an integer >= 1"),
    (argtypes.integer(1, 16), "17", "an integer from 1 to 16"),
    (argtypes.positive_number, "0", "a finite number > 0"),
    (argtypes.positive_number, "inf", "a finite number > 0"),
    (argtypes.positive_number, "nan", "a finite number > 0"),
    (argtypes.positive_number, "fast", "a finite number > 0"),
    (argtypes.from_rule(checks.NOISE), "1", "a number in [0, 1)"),
    (argtypes.from_rule(checks.SEED, int), "-3", "an integer >= 0"),
])
def test_a_bad_value_is_one_line_naming_option_value_and_range(capsys, kind, text, allowed):
    line = refused(capsys, parser_with("--x", kind), ["--x", text])
    assert line == f"tool: error: argument --x: '{text}' is not allowed; expected {allowed}"


@pytest.mark.parametrize("kind, text, value", [
    (argtypes.integer(1), "3", 3),
    (argtypes.integer(1, 16), "16", 16),
    (argtypes.positive_number, "0.25", 0.25),
    (argtypes.from_rule(checks.NOISE), "0", 0.0),
])
def test_a_good_value_is_converted(kind, text, value):
    parsed = parser_with("--x", kind).parse_args(["--x", text]).x
    assert parsed == value and type(parsed) is type(value)


def test_a_number_list_names_the_part_that_is_not_allowed(capsys):
    kind = argtypes.number_list(argtypes.positive_number)
    assert parser_with("--d", kind).parse_args(["--d", "1, 2.5,"]).d == (1.0, 2.5)
    line = refused(capsys, parser_with("--d", kind), ["--d", "1,inf"])
    assert line.endswith("argument --d: 'inf' is not allowed; expected a finite number > 0")


@pytest.mark.parametrize("text", ["", ",", " , ", "0.3,,0.6", ",1", "1,,"])
def test_a_number_list_refuses_an_empty_list_or_value(capsys, text):
    """An empty value is a slip (``--distances ""`` from an unset variable, ``0.3,,0.6``):
    refused, not dropped; one trailing comma is still allowed."""
    kind = argtypes.number_list(argtypes.positive_number)
    line = refused(capsys, parser_with("--d", kind), ["--d", text])
    assert line == (f"tool: error: argument --d: '{text}' is not allowed; expected one or more "
                    "comma-separated values, none of them empty")


def test_a_folder_is_a_path_that_is_not_empty(capsys):
    """``Path("")`` is the working directory, which an empty ``--out ""`` does not mean."""
    assert parser_with("--out", argtypes.folder).parse_args(["--out", "."]).out == Path(".")
    line = refused(capsys, parser_with("--out", argtypes.folder), ["--out", ""])
    assert line == ("tool: error: argument --out: '' is not allowed; expected a folder path "
                    "that is not empty")
