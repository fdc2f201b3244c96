"""metadata.yaml's text (mt_robot.bag.metadata.dump): the stack's metadata emitted by our
own block writer, anything else by libyaml's dumper where there is one; either gives the
data back and, for the stack's metadata, the pure-Python dumper's text."""
import pytest
import yaml

from mt_robot.analysis.synthetic import SyntheticRun, write_synthetic_bag
from mt_robot.bag import metadata


def test_a_bags_metadata_reads_back_and_reads_as_the_pure_python_dump(tmp_path):
    bag = write_synthetic_bag(tmp_path / "bag", SyntheticRun(n_modules=2, cycles=2))
    mapping = {metadata.ROOT_KEY: metadata.read_metadata_yaml(bag)}
    text = metadata.dump(mapping)
    assert "".join(metadata._block_lines(mapping, "")) == text   # not left to PyYAML
    assert yaml.safe_load(text) == mapping
    assert text == yaml.safe_dump(mapping, default_flow_style=False, sort_keys=False)
    assert len(mapping[metadata.ROOT_KEY]["topics_with_message_count"]) >= 5


def test_any_text_reads_back_as_its_data():
    mapping = {"name": "é" * 200, "n": [1, 2.5, None, True], "q": "- history: unknown\n"}
    assert yaml.safe_load(metadata.dump(mapping)) == mapping


@pytest.mark.parametrize("value", [
    "true", "Off", "null", "1.5", "12", ".inf", ".NaN", "x y", "a: b", "#c", "-x", "", "é",
    ".partial_0.mcap", "/odom", "RIHS01_0a", [], {}, [[1]], [{}, None, {"p": [1, {"q": 2}]}],
    {"d": {"e": [True, False, 0]}}, 2.5])
def test_the_block_writer_writes_what_pyyaml_writes(value):
    """Words PyYAML would quote or read as another type, and shapes the block writer does
    not write, go to PyYAML; the text is the pure-Python dumper's either way."""
    mapping = {"key": value, "after": 1}
    assert metadata.dump(mapping) == yaml.safe_dump(mapping, default_flow_style=False,
                                                    sort_keys=False)
