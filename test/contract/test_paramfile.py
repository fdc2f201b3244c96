"""Params files: what reading one refuses, through the library and a command that reads one."""
import pytest

from mt_robot.contract.paramfile import ConfigError, node_parameters, params_sections
from mt_robot.tools.cli import main


def test_a_params_file_that_is_not_utf8_text_is_refused_with_one_line(tmp_path, capsys):
    path = tmp_path / "latin-1.yaml"
    path.write_bytes("# thrust in \u00b5N\n/**:\n  ros__parameters: {}\n".encode("latin-1"))
    with pytest.raises(ConfigError, match=r"is not UTF-8 text \(byte 0xb5 at offset 12\)$"):
        node_parameters(path)
    assert main(["bringup", "--sim", "--params", str(path)]) == 2
    assert capsys.readouterr().err == (f"bringup: {path} is not UTF-8 text (byte 0xb5 at "
                                       f"offset 12)\n")


@pytest.mark.parametrize("command", [["bringup", "--sim", "--periods", "1"],
                                     ["sim", "calibrate", "--output", "unwritten.yaml"]])
def test_ros_parameters_that_are_not_a_mapping_are_refused_with_one_line(tmp_path, capsys,
                                                                         monkeypatch, command):
    """``ros__parameters: [1]`` used to fail with AttributeError ('list' object has no
    attribute 'items') in every command reading the file; now one line names the file and
    the section, exit code 2."""
    path = tmp_path / "list.yaml"
    path.write_text("gait_node:\n  ros__parameters: [1]\n")
    message = (f"{path}: section 'gait_node': ros__parameters = [1] is not allowed; "
               f"expected a mapping of parameter names to values")
    for read in (lambda: node_parameters(path, "gait_node"), lambda: params_sections(path)):
        with pytest.raises(ConfigError) as info:
            read()
        assert str(info.value) == message
    monkeypatch.chdir(tmp_path)   # where calibrate would write unwritten.yaml
    assert main([*command, "--params", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.endswith(f"{message}\n") and len(err.splitlines()) == 1, err
    assert not (tmp_path / "unwritten.yaml").exists()


def test_null_ros_parameters_are_an_empty_section(tmp_path):
    path = tmp_path / "empty.yaml"
    path.write_text("gait_node:\n  ros__parameters:\n")
    assert node_parameters(path, "gait_node") == {}


def test_a_params_file_that_is_not_yaml_is_one_line(tmp_path):
    """PyYAML's message spans lines (where, the line, a caret): a node's start-up error is
    one line."""
    from mt_robot.contract.paramfile import read_yaml
    path = tmp_path / "bad.yaml"
    path.write_text("gait_node:\n  ros__parameters: {period: [1\n")
    with pytest.raises(ConfigError) as info:
        read_yaml(path)
    # the rest is the parser's (libyaml's or PyYAML's own: "did not find expected ','")
    assert str(info.value).startswith(f"{path} is not valid YAML: while parsing a flow "
                                      "sequence at line 2, column 29")
    assert "\n" not in str(info.value) and "<unicode string>" not in str(info.value)


def test_params_files_read_as_pyyaml_s_safe_loader_reads_them(tmp_path):
    """read_yaml parses with libyaml where PyYAML has it: every config file, and scalars
    whose type YAML 1.1 decides (yes, 1e3, 0x1f, 010, ~, .inf, a date), come out as the
    pure-Python safe loader makes them."""
    import yaml
    from pathlib import Path
    from mt_robot.contract.paramfile import read_yaml
    tricky = tmp_path / "tricky.yaml"
    tricky.write_text("/**:\n  ros__parameters:\n    a: [yes, off, 1e3, 1.0e3, 0x1f, 010, ~, "
                      ".inf, -.nan, 2026-12-25, '7', +1, 1_000]\n    b: {c: !!str 3}\n")
    files = sorted(Path(__file__).resolve().parents[2].glob("config/*.yaml")) + [tricky]
    assert len(files) > 3
    for path in files:
        expected = yaml.safe_load(path.read_text())
        assert repr(read_yaml(path)) == repr(expected), path
