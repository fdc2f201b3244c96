"""BagLock: the writer's flock on its bag folder, holding the writer's pid (pure)."""
import os

import pytest

from mt_robot.bag.lock import LOCK_NAME, BagBusy, BagLock, is_being_written


def test_the_lock_file_holds_our_pid_over_a_dead_writers_longer_one(tmp_path):
    (tmp_path / LOCK_NAME).write_text("4194303999")   # a dead writer's, longer than ours
    lock = BagLock(tmp_path)
    assert (tmp_path / LOCK_NAME).read_text() == str(os.getpid())
    assert is_being_written(tmp_path)
    lock.release()
    assert not (tmp_path / LOCK_NAME).exists() and not is_being_written(tmp_path)
    lock.release()   # a second release is a no-op


def test_a_held_lock_is_refused_with_its_holders_pid_left_in_place(tmp_path):
    lock = BagLock(tmp_path)
    with pytest.raises(BagBusy, match=f"by process {os.getpid()}\\)"):
        BagLock(tmp_path)
    assert (tmp_path / LOCK_NAME).read_text() == str(os.getpid())
    lock.release()
    BagLock(tmp_path).release()   # free again once released
