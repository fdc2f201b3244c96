"""Output files written whole or not at all (mt_robot.common.outputs)."""
import errno

import pytest

from mt_robot.common.outputs import naming, write_all_or_none


def _writer(*names, fail_at=None):
    """A ``write(folder)`` that writes ``names`` (text = the name), raising a nameless
    ENOSPC OSError at ``fail_at``, as a full disk does."""
    def write(folder):
        paths = []
        for name in names:
            path = folder / name
            with naming(path):
                if name == fail_at:
                    raise OSError(errno.ENOSPC, "No space left on device")
                path.write_text(name)
            paths.append(path)
        return paths
    return write


def test_the_files_are_moved_in_and_an_earlier_runs_own_files_removed(tmp_path):
    (tmp_path / "old.csv").write_text("earlier run")
    (tmp_path / "notes.txt").write_text("the user's")
    paths = write_all_or_none(tmp_path, _writer("a.csv", "b.png"),
                              own_names=("a.csv", "b.png", "old.csv"))
    assert paths == [tmp_path / "a.csv", tmp_path / "b.png"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.csv", "b.png", "notes.txt"]
    assert (tmp_path / "a.csv").read_text() == "a.csv"


def test_a_failed_write_moves_nothing_and_names_the_file(tmp_path):
    (tmp_path / "a.csv").write_text("earlier run")
    with pytest.raises(OSError) as info:
        write_all_or_none(tmp_path, _writer("a.csv", "b.png", fail_at="b.png"),
                          own_names=("a.csv", "b.png"))
    assert info.value.filename == str(tmp_path / "b.png")
    assert [p.name for p in tmp_path.iterdir()] == ["a.csv"]   # no staging folder left
    assert (tmp_path / "a.csv").read_text() == "earlier run"


def test_a_folder_in_the_way_is_refused_before_anything_is_moved(tmp_path):
    (tmp_path / "b.png").mkdir()
    with pytest.raises(IsADirectoryError) as info:
        write_all_or_none(tmp_path, _writer("a.csv", "b.png"))
    assert info.value.filename == str(tmp_path / "b.png")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.png"]


def test_a_folder_made_for_a_failed_run_is_removed(tmp_path):
    out = tmp_path / "report"
    out.mkdir()
    with pytest.raises(OSError):
        write_all_or_none(out, _writer("a.csv", fail_at="a.csv"), made_for_it=True)
    assert not out.exists()
