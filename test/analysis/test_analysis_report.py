"""``matter-transport analyze`` on synthetic bags: exact bacs, the report files, partial
results and clear errors for bags that are not ours, cut short or missing topics."""
from __future__ import annotations

import csv
import dataclasses
import json

import numpy as np
import pytest

from mt_robot.tools import cli
from mt_robot.analysis import synthetic
from mt_robot.analysis.report import Options, analyze
from mt_robot.analysis.run import load_run
from mt_robot.analysis.synthetic import (MS, Placement, SyntheticRun, expected_bacs,
                                         random_placements, write_synthetic_bag)
from mt_robot.bag.reader import BagReader
from mt_robot.bag.topic import installed_topic
from mt_robot.bag.writer import BagWriter

PLACED = SyntheticRun(n_modules=2, cycles=5, placements={
    (0, 1): Placement(50 * MS, 200 * MS),           # late and short
    (1, 2): Placement(0, 0),                        # lost
    (2, 3): Placement(100 * MS, None, 300 * MS),    # late, then down into the swing
    (3, 0): Placement(490 * MS, 10 * MS)})          # touches in the last sample only


@pytest.fixture(scope="module")
def placed_bag(tmp_path_factory):
    return write_synthetic_bag(tmp_path_factory.mktemp("bags") / "placed", PLACED)


@pytest.mark.parametrize("contacts", ["measured", "effort"])
def test_placed_bacs_come_back_exactly(placed_bag, contacts):
    report = analyze(load_run(placed_bag), Options(contacts=contacts))
    assert report.bacs == expected_bacs(PLACED)
    assert report.contacts.source == ("contacts/measured" if contacts == "measured"
                                      else "joint_states effort")
    assert report.loss.lost == 1 and report.loss.n == 20
    assert not report.missing


def test_cycles_velocity_and_transport(placed_bag):
    report = analyze(load_run(placed_bag), Options(distances=(0.1, 5.0)))
    assert report.period == PLACED.period and report.period_source == "gait_parameters"
    assert report.v_open == PLACED.v_open and report.v_open_source == "gait_parameters"
    cycles = {c.index: c for c in report.cycles}
    assert sorted(cycles) == list(range(6))  # the sixth is the swing after the last bacs
    # Each cycle moves v_open * T times its share of the planned contact time.
    shares = {0: (3 + 0.02) / 4, 1: (0.4 + 3) / 4, 2: 3 / 4, 3: (0.8 + 3) / 4, 4: 1.0}
    for index, share in shares.items():
        assert cycles[index].displacement == pytest.approx(0.05 * share)
        assert cycles[index].clean == (share == 1.0)
    assert report.velocity_ratios[:5] == pytest.approx([shares[k] for k in range(5)])
    (d1, t1), (d2, t2) = report.transport_times
    assert (d1, d2) == (0.1, 5.0) and t2 is None and 2.0 < t1 < 3.0


def test_v_open_measured_on_clean_cycles_when_the_bag_has_none(tmp_path):
    run = SyntheticRun(n_modules=1, cycles=4, v_open_in_bag=False,
                       placements={(0, 1): Placement(0, 0)})
    report = analyze(load_run(write_synthetic_bag(tmp_path / "bag", run)))
    assert report.v_open == pytest.approx(run.v_open)
    assert report.v_open_source == "median velocity of the 3 clean cycles"
    assert analyze(load_run(tmp_path / "bag"), Options(v_open=0.1)).v_open_source == "--v-open"


def test_v_open_from_the_best_cycles_when_none_is_clean(tmp_path):
    losses = {(0, c): Placement(0, 0) for c in range(4)}
    losses[1, 3] = Placement(0, 0)  # cycle 3 loses two of four bacs: half speed
    run = SyntheticRun(n_modules=2, cycles=4, v_open_in_bag=False, placements=losses)
    report = analyze(load_run(write_synthetic_bag(tmp_path / "bag", run)))
    speeds = [c.velocity for c in report.cycles]
    assert not any(c.clean for c in report.cycles)
    assert report.v_open == pytest.approx(np.quantile(speeds, 0.9))
    assert report.v_open_source == "90% quantile of the 5 cycle velocities (no clean cycle)"


def test_cli_writes_tables_plots_and_summary(placed_bag, tmp_path, capsys):
    out = tmp_path / "report"
    assert cli.main(["analyze", str(placed_bag), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "b-hat = 0.050 (1/20 lost)" in printed and "KS D =" in printed
    assert {p.name for p in out.iterdir()} == {
        "bacs.csv", "cycles.csv", "transport.csv", "summary.json", "tau_u_cdf.png",
        "v_ratio_cdf.png", "transport.png", "bac_raster.png"}
    with open(out / "bacs.csv") as stream:
        rows = list(csv.DictReader(stream))
    assert len(rows) == 20
    lost = [r for r in rows if r["lost"] == "1"]
    assert [(r["leg"], r["cycle"], r["tau_u"], r["c1"]) for r in lost] == \
        [("leg_0_right", "2", "0", "")]
    late = next(r for r in rows if r["leg"] == "leg_0_left" and r["cycle"] == "1")
    assert (float(late["c1"]), float(late["tau_u"]), float(late["tau"])) == (0.05, 0.2, 0.5)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["bacs"]["b_hat"] == 0.05 and summary["complete"] is True
    assert summary["gait_parameters"]["period"] == 1.0 and summary["missing"] == []
    assert summary["fit"]["n"] == 19 and summary["cycles"]["measured"] == 6
    assert (out / "bac_raster.png").read_bytes()[:4] == b"\x89PNG"


def test_without_contacts_the_cycles_still_give_v_over_v_open(placed_bag):
    run = dataclasses.replace(load_run(placed_bag), measured=None, joint_states=None)
    report = analyze(run, Options(v_open=0.1))
    assert report.loss is None and report.cycles
    assert report.velocity_ratio.n == len(report.velocity_ratios) == len(report.cycles)


@pytest.mark.parametrize("contacts", ["measured", "effort"])
def test_a_contact_source_without_a_leg_is_named_missing(placed_bag, contacts):
    run = load_run(placed_bag)   # a bag of a robot whose names are not the ones it says
    field = "measured" if contacts == "measured" else "joint_states"
    series = getattr(run, field)
    run = dataclasses.replace(run, **{field: dataclasses.replace(
        series, names=tuple(f"{name}_x" for name in series.names))})
    report = analyze(run, Options(contacts=contacts, effort_threshold=0.1))
    assert report.bacs and report.loss is None
    topic = "contacts/measured" if contacts == "measured" else "joint_states"
    assert [m for m in report.missing if m.startswith(f"{topic} has no entry for leg_0_left")]


def test_odometry_that_is_not_finite_is_counted_and_left_out(tmp_path, monkeypatch, capsys):
    """An odometry estimate that blew up for two samples (NaN, inf): the analysis goes on
    without them and says so (a NaN in the summary made analyze fail writing it)."""
    signals = synthetic.signals

    def blown_up(run):
        stamps, intended, contact, x = signals(run)
        x = x.astype(float)
        x[[40, len(x) - 1]] = np.nan, np.inf
        return stamps, intended, contact, x

    monkeypatch.setattr(synthetic, "signals", blown_up)
    bag = write_synthetic_bag(tmp_path / "bag", PLACED)
    monkeypatch.undo()
    run = load_run(bag)
    assert "/odom: 2 messages with a non-finite pose left out" in run.problems
    assert len(run.odom.x) == len(synthetic.signals(PLACED)[0]) - 2
    assert np.isfinite(run.odom.x).all()
    assert cli.main(["analyze", str(bag), "--out", str(tmp_path / "out")]) == 0
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert "/odom: 2 messages with a non-finite pose left out" in summary["problems"]


def test_bag_without_contacts_gives_intended_bacs_only(tmp_path, capsys):
    source = write_synthetic_bag(tmp_path / "full", SyntheticRun(n_modules=1, cycles=3))
    stripped = tmp_path / "stripped"
    with BagReader(source) as reader, BagWriter(stripped) as writer:
        channels = {}
        for m in reader.messages(topics=["/contacts/intended", "/gait_parameters"]):
            if m.topic.name not in channels:
                channels[m.topic.name] = writer.add_topic(m.topic)
            writer.write(channels[m.topic.name], m.data, m.log_time)
    assert cli.main(["analyze", str(stripped), "--out", str(tmp_path / "out")]) == 1
    printed = capsys.readouterr().out
    assert "missing: neither contacts/measured nor joint_states efforts" in printed
    assert "missing: no odom" in printed
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["bacs"]["intended"] == 6 and summary["bacs"]["observed"] == 0
    assert summary["bacs"]["b_hat"] is None and summary["transport"] is None
    assert (tmp_path / "out" / "bac_raster.png").exists()
    assert not (tmp_path / "out" / "tau_u_cdf.png").exists()


def test_bag_not_closed_is_analysed_up_to_its_last_chunk(placed_bag, tmp_path, capsys):
    cut = tmp_path / "cut"
    cut.mkdir()
    data = (placed_bag / "placed_0.mcap").read_bytes()
    (cut / "cut_0.mcap").write_bytes(data[:len(data) - 200])  # loses the summary only
    assert cli.main(["analyze", str(cut), "--out", str(tmp_path / "out")]) == 1
    assert "bag not closed" in capsys.readouterr().out
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["bacs"]["lost"] == 1


def test_foreign_bag_and_no_robot_topics_are_bad_input(tmp_path, capsys):
    (tmp_path / "foreign.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 40)
    assert cli.main(["analyze", str(tmp_path / "foreign.mcap"), "--out",
                     str(tmp_path / "out")]) == 2
    assert capsys.readouterr().err.startswith("analyze: ")
    chatter = tmp_path / "chatter"
    with BagWriter(chatter) as writer:
        writer.add_topic(installed_topic("/chatter", "std_msgs/msg/String"))
    assert cli.main(["analyze", str(chatter), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "nothing to analyse" in err and "no contacts/intended" in err and "no odom" in err
    assert not (tmp_path / "out").exists()


def test_two_robots_need_a_namespace(tmp_path, capsys):
    source = write_synthetic_bag(tmp_path / "one", SyntheticRun(n_modules=1, cycles=2))
    two = tmp_path / "two"
    with BagReader(source) as reader, BagWriter(two) as writer:
        channels = {}
        for m in reader.messages():
            for ns in ("/r1", "/r2"):
                name = ns + m.topic.name
                if name not in channels:
                    channels[name] = writer.add_topic(
                        installed_topic(name, m.topic.type, m.topic.qos_profiles))
                writer.write(channels[name], m.data, m.log_time)
    assert cli.main(["analyze", str(two), "--out", str(tmp_path / "out")]) == 2
    assert "several robots (/r1/, /r2/); choose one with --namespace" in capsys.readouterr().err
    assert cli.main(["analyze", str(two), "--out", str(tmp_path / "out"),
                     "--namespace", "r2"]) == 0
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["namespace"] == "/r2/"


def test_random_losses_estimate_b(tmp_path):
    run = SyntheticRun(n_modules=3, cycles=8, step=20 * MS)
    run = SyntheticRun(n_modules=3, cycles=8, step=20 * MS,
                       placements=random_placements(run, loss=0.25, seed=7))
    report = analyze(load_run(write_synthetic_bag(tmp_path / "random", run)))
    planned_lost = sum(1 for p in run.placements.values() if p.tau_u == 0)
    assert report.loss.lost == planned_lost and report.loss.n == 48
    assert report.loss.low <= 0.25 <= report.loss.high
    assert np.all(report.ratios <= 1.0)


def test_undecodable_messages_are_problems_and_schemaless_types_fall_back(tmp_path):
    source = write_synthetic_bag(tmp_path / "full", SyntheticRun(n_modules=1, cycles=3))
    odd = tmp_path / "odd"
    with BagReader(source) as reader, BagWriter(odd) as writer:
        channels = {}
        for m in reader.messages():
            if m.topic.name not in channels:
                topic = m.topic
                if topic.name == "/gait_parameters":  # a channel without its definition
                    topic = dataclasses.replace(topic, definition="", schema_encoding="")
                channels[topic.name] = writer.add_topic(topic)
            data = b"\x00\x01\x00\x00\xff" if m.topic.name == "/odom" else m.data
            writer.write(channels[m.topic.name], data, m.log_time)
    run = load_run(odd)
    assert run.gait_parameters and run.odom is None
    assert len(run.problems) == 1  # reported once, not once per message
    assert run.problems[0].startswith("/odom: a nav_msgs/msg/Odometry message does not decode")
    report = analyze(run)
    assert report.bacs == expected_bacs(SyntheticRun(n_modules=1, cycles=3))
    assert report.missing == ["odom recorded but none of its messages usable: no "
                              "displacement, velocity or transport time"]


def test_progress_bar_on_long_bags(placed_bag, tmp_path, capsys, monkeypatch):
    from mt_robot.analysis import cli as analyze_cli
    monkeypatch.setattr(analyze_cli, "PROGRESS_MIN_BYTES", 0)  # every bag counts as long
    assert cli.main(["analyze", str(placed_bag), "--out", str(tmp_path / "out")]) == 0
    assert "reading" in capsys.readouterr().err
    assert cli.main(["analyze", str(placed_bag), "--out", str(tmp_path / "out"),
                     "--no-progress"]) == 0
    assert "reading" not in capsys.readouterr().err


@pytest.mark.parametrize("option, message", [
    ("--v-open=inf", "argument --v-open: 'inf' is not allowed; expected a finite number > 0"),
    ("--distances=1,inf", "argument --distances: 'inf' is not allowed; expected a finite "
                          "number > 0"),
    ("--v-open=nan", "argument --v-open: 'nan' is not allowed"),
])
def test_infinite_numbers_are_refused_by_the_parser(placed_bag, tmp_path, capsys, option,
                                                    message):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["analyze", str(placed_bag), "--out", str(tmp_path / "out"), option])
    assert exit_info.value.code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_an_out_folder_that_cannot_be_made_gives_one_line(placed_bag, tmp_path, capsys):
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    for out, reason in ((a_file, "a file of that name exists"),
                        ("/proc/x", "No such file or directory")):
        assert cli.main(["analyze", str(placed_bag), "--out", str(out)]) == 2
        assert capsys.readouterr().err == f"analyze: --out = '{out}' is not allowed; " \
                                          f"expected a folder that can be created ({reason})\n"


@pytest.mark.ros
@pytest.mark.parametrize("command", ["analyze", "bag info"])
def test_a_reader_that_goes_away_gets_no_traceback(placed_bag, tmp_path, command):
    """`... | head -1`: the pipe is closed before the command writes anything."""
    import subprocess
    import sys
    from pathlib import Path
    args = [str(Path(sys.executable).parent / "matter-transport"), *command.split(),
            str(placed_bag)]
    if command == "analyze":
        args += ["--out", str(tmp_path / "out")]
    process = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    process.stdout.close()
    _, err = process.communicate(timeout=120)
    assert b"Error" not in err and b"Traceback" not in err and b"Exception" not in err, err
    assert process.returncode == 1


def copy_bag(source, target, topics=None, chunk_size=None, data=None):
    """A copy of ``source`` (only ``topics`` if given; chunks of ``chunk_size`` bytes; each
    message's bytes ``data(message)`` if given, the message left out where that is None)."""
    options = {} if chunk_size is None else {"chunk_size": chunk_size}
    with BagReader(source) as reader, BagWriter(target, **options) as writer:
        channels = {}
        for m in reader.messages(topics=topics):
            payload = m.data if data is None else data(m)
            if payload is None:
                continue
            if m.topic.name not in channels:
                channels[m.topic.name] = writer.add_topic(m.topic)
            writer.write(channels[m.topic.name], payload, m.log_time)
    return target


def test_odom_without_cycles_does_not_claim_no_cycle_moved(placed_bag, tmp_path):
    report = analyze(load_run(copy_bag(placed_bag, tmp_path / "odom", ["/odom"])))
    assert report.transport is not None and report.transport[1][-1] > 0
    assert "no v_open: none in the bag and no cycles to measure it on; pass --v-open" in \
        report.missing
    assert not any("moved forward" in item for item in report.missing)


def test_a_topic_of_another_type_is_named_not_called_missing(tmp_path, capsys):
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    text = bytes(store.serialize_cdr(store.types["std_msgs/msg/String"](data='{"leg": 1}'),
                                     "std_msgs/msg/String"))
    with BagWriter(tmp_path / "json") as writer:
        channel = writer.add_topic(installed_topic("/contacts/intended", "std_msgs/msg/String"))
        for k in range(3):
            writer.write(channel, text, k)
    assert cli.main(["analyze", str(tmp_path / "json"), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "/contacts/intended is std_msgs/msg/String, not sensor_msgs/msg/JointState: no " \
           "bacs and no cycles" in err and "Traceback" not in err


@pytest.mark.parametrize("string_first", [True, False])
def test_a_second_channel_of_another_type_on_a_topic_is_left_out_alone(placed_bag, tmp_path,
                                                                       string_first):
    """Two channels of /contacts/intended, JointState and String (two publishers that
    disagree): the String one is named and not used, whichever comes first; the JointState
    one gives the same bacs as alone (the first channel's type decided for both: a
    traceback or every bac dropped)."""
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    text = bytes(store.serialize_cdr(store.types["std_msgs/msg/String"](data="{}"),
                                     "std_msgs/msg/String"))
    target = tmp_path / "two_types"
    with BagReader(placed_bag) as reader, BagWriter(target) as writer:
        string = writer.add_topic(installed_topic("/contacts/intended", "std_msgs/msg/String")) \
            if string_first else None
        channels = {}
        for m in reader.messages():
            if m.topic.name not in channels:
                channels[m.topic.name] = writer.add_topic(m.topic)
            writer.write(channels[m.topic.name], m.data, m.log_time)
            if string is None and m.topic.name == "/contacts/intended":
                string = writer.add_topic(installed_topic("/contacts/intended",
                                                          "std_msgs/msg/String"))
            if string is not None:
                writer.write(string, text, m.log_time)
    alone, both = analyze(load_run(placed_bag)), analyze(load_run(target))
    assert both.bacs is not None and both.bacs == alone.bacs
    assert ("/contacts/intended is std_msgs/msg/String, not sensor_msgs/msg/JointState: not "
            "used") in both.run.problems


def test_a_bag_compressed_message_by_message_is_read_as_its_messages(placed_bag, tmp_path):
    """rosbag2's --compression-mode message (zstd) stores each message as a zstd frame and
    says so in metadata.yaml: the analysis used to find no topic decodable and report
    "no contacts/intended"."""
    import yaml
    import zstandard
    from mt_robot.bag import metadata as bag_metadata
    target = copy_bag(placed_bag, tmp_path / "per_message",
                      data=lambda m: zstandard.compress(m.data))
    meta = bag_metadata.read_metadata_yaml(target)
    meta.update(compression_mode="MESSAGE", compression_format="zstd")
    (target / "metadata.yaml").write_text(yaml.safe_dump({bag_metadata.ROOT_KEY: meta}))
    alone, compressed = analyze(load_run(placed_bag)), analyze(load_run(target))
    assert compressed.run.problems == [] and compressed.bacs == alone.bacs
    assert compressed.bacs is not None


def _split_bag(source, target, parts: int):
    """``source`` as rosbag2 splits a bag (--max-bag-size): ``parts`` complete MCAP files of
    consecutive messages, each channel in the files that have its messages, and one
    metadata.yaml listing them in order."""
    import shutil
    import yaml
    from mt_robot.bag import metadata as bag_metadata
    with BagReader(source) as reader:
        messages = list(reader.messages())
    names = [f"split_{k}.mcap" for k in range(parts)]
    target.mkdir()
    for k, name in enumerate(names):
        with BagWriter(target / f"part{k}", file_name=name) as writer:
            channels = {}
            for m in messages[k * len(messages) // parts:(k + 1) * len(messages) // parts]:
                if m.topic.name not in channels:
                    channels[m.topic.name] = writer.add_topic(m.topic)
                writer.write(channels[m.topic.name], m.data, m.log_time)
        (target / f"part{k}" / name).rename(target / name)
        meta = bag_metadata.read_metadata_yaml(target / f"part{k}")
        shutil.rmtree(target / f"part{k}")
        if k == 0:
            whole = meta
        else:
            whole["files"] += meta["files"]
    whole["relative_file_paths"] = names
    (target / "metadata.yaml").write_text(yaml.safe_dump({bag_metadata.ROOT_KEY: whole}))
    return target


def test_a_split_bag_is_read_file_after_file(placed_bag, tmp_path, capsys):
    """rosbag2's --max-bag-size splits a bag into files whose topics span them (the latched
    ones only in the first): the folder is analysed as the one bag; one file of it read
    alone is a partial report naming the others (it was a full one, with the gait
    parameters of file 0 missing unsaid); bag info and recover ask for one file."""
    split = _split_bag(placed_bag, tmp_path / "split", 3)
    alone, whole = analyze(load_run(placed_bag)), analyze(load_run(split))
    assert whole.bacs == alone.bacs and whole.v_open == alone.v_open
    assert whole.run.message_count == alone.run.message_count
    assert whole.missing == alone.missing and not whole.partial
    part = analyze(load_run(split / "split_1.mcap"))
    assert part.partial and part.missing[0] == (
        "the other files of this split bag (split_0.mcap, split_2.mcap): only this one was "
        "read; analyze the bag folder to read all")
    assert cli.main(["analyze", str(split / "split_1.mcap"), "--out", str(tmp_path / "p"),
                     "--no-progress"]) == 1
    capsys.readouterr()
    for argv in (["bag", "info", str(split)], ["bag", "recover", str(split)]):
        assert cli.main(argv) == 2
        assert capsys.readouterr().err == (
            f"bag {argv[1]}: {split} is a bag split into 3 files (split_0.mcap, split_1.mcap, "
            "split_2.mcap); name one of them\n")
    assert cli.main(["bag", "info", str(split / "split_2.mcap")]) == 0


def test_odometry_recorded_from_after_the_gait_start_gives_no_transport_times(placed_bag,
                                                                              tmp_path):
    """A recorder started after the gait: the position at the start is unknown, and taking
    odom's first sample for it made T_[D] short with nothing said."""
    full = analyze(load_run(placed_bag))
    assert full.t0 is not None and full.transport_times
    assert not any(item.startswith("odom starts") for item in full.missing)
    cut = full.t0 + 1_000_000_000
    target = copy_bag(placed_bag, tmp_path / "late", data=lambda m: None if (
        m.topic.name == "/odom" and m.log_time < cut) else m.data)
    late = analyze(load_run(target))
    assert late.transport_times == [] and late.partial
    [line] = [item for item in late.missing if item.startswith("odom starts")]
    assert line.startswith("odom starts 1.0") and "no transport times" in line
    assert late.bacs == full.bacs


def test_header_stamps_that_step_back_are_reported(placed_bag, tmp_path):
    """A clock stepped back 2 s halfway (NTP, a reset): the samples, sorted by stamp,
    interleave the two stretches and bacs vanish; it used to pass without a word. A late
    sample a few spacings back is not a clock step and is not reported."""
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    full = analyze(load_run(placed_bag))
    middle = (full.t0 + int(full.run.odom.stamps[-1])) // 2

    def shifted(message, back_ns):
        msg = store.deserialize_cdr(message.data, message.topic.type)
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if stamp >= middle:
            stamp -= back_ns
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        return bytes(store.serialize_cdr(msg, message.topic.type))

    for name, back_ns in (("stepped", 2_000_000_000), ("jitter", 30_000_000)):
        copy_bag(placed_bag, tmp_path / name, data=lambda m: shifted(m, back_ns)
                 if m.topic.name == "/odom" else m.data)
    stepped = load_run(tmp_path / "stepped").problems
    [problem] = [p for p in stepped if p.startswith("/odom: header stamps go back by 1.99")]
    assert "a clock stepped back?" in problem
    assert not any("go back" in p for p in load_run(tmp_path / "jitter").problems)
    assert not any("go back" in p for p in full.run.problems)


def test_nothing_to_analyse_says_why_the_recorded_topics_are_unusable(tmp_path, capsys):
    """Every contacts/intended and odom message undecodable: the one line named them as
    absent ("no contacts/intended", "no odom") and never printed why."""
    source = write_synthetic_bag(tmp_path / "full", SyntheticRun(n_modules=1, cycles=3))
    target = copy_bag(source, tmp_path / "undecodable", data=lambda m: b"\x00\x01\x00\x00\xff"
                      if m.topic.name in ("/odom", "/contacts/intended") else m.data)
    assert cli.main(["analyze", str(target), "--out", str(tmp_path / "out"),
                     "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert ("contacts/intended recorded but none of its messages usable: no bacs and no "
            "cycles; odom recorded but none of its messages usable") in err
    assert "/odom: a nav_msgs/msg/Odometry message does not decode" in err


def test_a_trial_still_running_when_the_recording_stopped_says_how_far_the_bag_goes(
        placed_bag, tmp_path):
    """A bag stopped with Ctrl-C holds only the bridge's start-of-trial summary: the line
    read 'trial: running at t = 0.000 s' for a bag of many seconds."""
    import json
    from rosbags.typesys import Stores, get_typestore
    from mt_robot.analysis.output import summary_text
    store = get_typestore(Stores.ROS2_JAZZY)
    text = bytes(store.serialize_cdr(store.types["std_msgs/msg/String"](
        data=json.dumps({"outcome": "running", "sim_time": 0.0})), "std_msgs/msg/String"))
    stopped = tmp_path / "stopped"
    with BagReader(placed_bag) as reader, BagWriter(stopped) as writer:
        summary = writer.add_topic(installed_topic("/trial_summary", "std_msgs/msg/String"))
        writer.write(summary, text, 0)
        channels = {}
        for m in reader.messages():
            if m.topic.name not in channels:
                channels[m.topic.name] = writer.add_topic(m.topic)
            writer.write(channels[m.topic.name], m.data, m.log_time)
    lines = summary_text(analyze(load_run(stopped))).splitlines()
    assert ("trial: running at t = 0.000 s (the simulator's trial_summary, its last; the bag "
            "goes on to t = 7.000 s)") in lines
