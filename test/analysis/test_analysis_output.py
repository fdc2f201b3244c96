"""``matter-transport analyze``'s output folder and its refusals: a report is written whole
or not at all, never mixed with an earlier one, and damage, an empty ``--out`` or
``--distances`` and a wrong ``--namespace`` are each said in one line."""
from __future__ import annotations

import errno
import json
import struct

import pytest

from mt_robot.analysis.synthetic import SyntheticRun, write_synthetic_bag
from mt_robot.bag.topic import installed_topic
from mt_robot.bag.writer import BagWriter
from mt_robot.tools import cli
from test_analysis_report import copy_bag

RUN = SyntheticRun(n_modules=1, cycles=3)
FULL_REPORT = {"bacs.csv", "cycles.csv", "transport.csv", "summary.json", "tau_u_cdf.png",
               "v_ratio_cdf.png", "transport.png", "bac_raster.png"}


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    return write_synthetic_bag(tmp_path_factory.mktemp("bags") / "run", RUN)


def analyze(*argv) -> int:
    return cli.main(["analyze", *map(str, argv)])


def snapshot(folder):
    """Every file of ``folder`` with its bytes (a folder as None)."""
    return {p.name: None if p.is_dir() else p.read_bytes() for p in folder.iterdir()}


def test_a_folder_in_the_way_of_a_report_file_is_named_and_nothing_is_written(bag, tmp_path,
                                                                              capsys):
    out = tmp_path / "blocked"
    (out / "summary.json").mkdir(parents=True)
    assert analyze(bag, "--out", out) == 2
    captured = capsys.readouterr()
    assert captured.err == (f"analyze: --out: {out / 'summary.json'}: cannot be written (a "
                            "folder of that name is in the way)\n")
    assert "Traceback" not in captured.err and captured.out == ""
    assert snapshot(out) == {"summary.json": None}


def test_a_report_that_cannot_be_written_whole_leaves_the_earlier_one_as_it_was(bag, tmp_path,
                                                                                capsys):
    out = tmp_path / "report"
    assert analyze(bag, "--out", out) == 0
    (out / "transport.png").unlink()
    (out / "transport.png").mkdir()
    before = snapshot(out)
    assert analyze(bag, "--out", out, "--v-open", "0.5") == 2
    assert capsys.readouterr().err == (f"analyze: --out: {out / 'transport.png'}: cannot be "
                                       "written (a folder of that name is in the way)\n")
    assert snapshot(out) == before


def test_a_failed_write_names_the_file_and_leaves_no_folder(bag, tmp_path, capsys,
                                                            monkeypatch):
    from matplotlib.figure import Figure

    def full_disk(self, *args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")   # no file name, as a write

    monkeypatch.setattr(Figure, "savefig", full_disk)
    out = tmp_path / "new" / "report"
    assert analyze(bag, "--out", out) == 2
    assert capsys.readouterr().err == (f"analyze: --out: {out / 'tau_u_cdf.png'}: cannot be "
                                       "written (No space left on device)\n")
    assert not out.exists()


def test_a_second_report_into_the_same_folder_leaves_none_of_the_first(bag, tmp_path, capsys):
    """Bag B has bacs but no odometry: no cycles, no transport. Its report must not keep A's
    cycles.csv, v_ratio_cdf.png, ... beside a summary.json that says 0 cycles; the user's
    own files in the folder stay."""
    out = tmp_path / "report"
    assert analyze(bag, "--out", out) == 0
    assert {p.name for p in out.iterdir()} == FULL_REPORT
    (out / "notes.txt").write_text("mine")
    (out / "plots").mkdir()
    no_cycles = copy_bag(bag, tmp_path / "no_cycles",
                         topics=["/contacts/intended", "/gait_parameters"])
    assert analyze(no_cycles, "--out", out) == 1
    assert {p.name for p in out.iterdir()} == {"bacs.csv", "summary.json", "bac_raster.png",
                                               "notes.txt", "plots"}
    assert (out / "notes.txt").read_text() == "mine"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["cycles"]["measured"] == 0 and summary["bag"] == str(no_cycles)


def chunk_offsets(mcap_path) -> list[int]:
    """File offsets of the chunk records of an MCAP file (magic, then opcode + length)."""
    data = mcap_path.read_bytes()
    offsets, pos = [], 8
    while pos + 9 <= len(data):
        opcode, length = struct.unpack_from("<BQ", data, pos)
        if opcode == 0x06:
            offsets.append(pos)
        if opcode == 0x0F:   # data end
            break
        pos += 9 + length
    return offsets


def test_a_chunk_failing_its_crc_is_named_with_its_offset(bag, tmp_path, capsys):
    damaged = copy_bag(bag, tmp_path / "damaged", chunk_size=4096)
    mcap = damaged / "damaged_0.mcap"
    offsets = chunk_offsets(mcap)
    offset = offsets[len(offsets) // 2]
    data = bytearray(mcap.read_bytes())
    crc = offset + 9 + 8 + 8 + 8   # record header, then start, end and size of the chunk
    data[crc] ^= 0x01
    mcap.write_bytes(bytes(data))
    assert analyze(damaged, "--out", tmp_path / "out") == 1
    first = capsys.readouterr().out.splitlines()[0]
    assert first.endswith(f"messages (bag damaged: read up to the damage at offset {offset}: "
                          "a chunk fails its CRC check)")
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert (summary["damage"], summary["damage_offset"]) == ("a chunk fails its CRC check",
                                                             offset)


def test_a_bag_cut_before_any_message_says_it_is_cut(bag, tmp_path, capsys):
    cut = tmp_path / "cut"
    cut.mkdir()
    (cut / "cut_0.mcap").write_bytes((bag / "run_0.mcap").read_bytes()[:1024])
    assert analyze(cut, "--out", tmp_path / "out") == 2
    err = capsys.readouterr().err
    assert err.startswith(f"analyze: nothing to analyse in {cut}: no contacts/intended")
    assert "; bag not closed: read up to the damage at offset " in err
    assert "the file ends inside a record" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_an_empty_out_is_refused_and_nothing_is_written(bag, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exit_info:
        analyze(bag, "--out", "")
    assert exit_info.value.code == 2
    assert capsys.readouterr().err.splitlines()[-1].endswith(
        "argument --out: '' is not allowed; expected a folder path that is not empty")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("text", ["", ",", "0.3,,0.6", " , 0.5"])
def test_empty_distances_are_refused(bag, tmp_path, capsys, text):
    with pytest.raises(SystemExit) as exit_info:
        analyze(bag, "--out", tmp_path / "out", f"--distances={text}")
    assert exit_info.value.code == 2
    assert capsys.readouterr().err.splitlines()[-1].endswith(
        f"argument --distances: '{text}' is not allowed; expected one or more "
        "comma-separated values, none of them empty")
    assert not (tmp_path / "out").exists()


def test_a_namespace_without_robot_topics_names_those_the_bag_has(bag, tmp_path, capsys):
    assert analyze(bag, "--out", tmp_path / "out", "--namespace", "/nope") == 2
    assert capsys.readouterr().err == (
        "analyze: --namespace = '/nope' is not allowed; expected one of ['/'] (the "
        "namespaces of the bag's robot topics)\n")
    assert analyze(bag, "--out", tmp_path / "out", "--namespace", "/") == 0
    chatter, empty = tmp_path / "chatter", tmp_path / "empty"
    with BagWriter(chatter) as writer:
        channel = writer.add_topic(installed_topic("/chatter", "std_msgs/msg/String"))
        writer.write(channel, b"\x00\x01\x00\x00\x01\x00\x00\x00\x00", 1)
    with BagWriter(empty) as writer:
        writer.add_topic(installed_topic("/chatter", "std_msgs/msg/String"))
    capsys.readouterr()
    for path, has in ((chatter, "none (its topics: /chatter)"), (empty, "no messages")):
        assert analyze(path, "--out", tmp_path / "out2", "--namespace", "r1") == 2
        assert capsys.readouterr().err == (
            "analyze: --namespace = 'r1' is not allowed; expected a namespace of robot "
            f"topics, but the bag has {has}\n")
    assert not (tmp_path / "out2").exists()
