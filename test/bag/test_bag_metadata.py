"""metadata.yaml's text (mt_robot.bag.metadata.dump): libyaml's dumper where there is one
gives the data back and, for the stack's metadata, the pure-Python dumper's text."""
import yaml

from mt_robot.analysis.synthetic import SyntheticRun, write_synthetic_bag
from mt_robot.bag import metadata


def test_a_bags_metadata_reads_back_and_reads_as_the_pure_python_dump(tmp_path):
    bag = write_synthetic_bag(tmp_path / "bag", SyntheticRun(n_modules=2, cycles=2))
    mapping = {metadata.ROOT_KEY: metadata.read_metadata_yaml(bag)}
    text = metadata.dump(mapping)
    assert yaml.safe_load(text) == mapping
    assert text == yaml.safe_dump(mapping, default_flow_style=False, sort_keys=False)
    assert len(mapping[metadata.ROOT_KEY]["topics_with_message_count"]) >= 5


def test_any_text_reads_back_as_its_data():
    mapping = {"name": "é" * 200, "n": [1, 2.5, None, True], "q": "- history: unknown\n"}
    assert yaml.safe_load(metadata.dump(mapping)) == mapping
