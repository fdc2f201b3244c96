"""Params files: what reading one refuses, through the library and a command that reads one."""
import pytest

from mt_robot.contract.paramfile import ConfigError, node_parameters
from mt_robot.tools.cli import main


def test_a_params_file_that_is_not_utf8_text_is_refused_with_one_line(tmp_path, capsys):
    path = tmp_path / "latin-1.yaml"
    path.write_bytes("# thrust in \u00b5N\n/**:\n  ros__parameters: {}\n".encode("latin-1"))
    with pytest.raises(ConfigError, match=r"is not UTF-8 text \(byte 0xb5 at offset 12\)$"):
        node_parameters(path)
    assert main(["bringup", "--sim", "--params", str(path)]) == 2
    assert capsys.readouterr().err == (f"bringup: {path} is not UTF-8 text (byte 0xb5 at "
                                       f"offset 12)\n")
