"""Writing a command's output files into a folder whole or not at all (pure: no rclpy).

``analyze`` and ``model fig3`` write several files into a folder the user names. A write
that failed half-way (a folder in the way, a full disk) used to leave some files new and
some from an earlier run, and the error named only the folder. :func:`write_all_or_none`
writes them aside first and moves them in once every one is written; :func:`naming` puts
the file's name in an error that has none.
"""
from __future__ import annotations

import errno
import os
import shutil
import tempfile
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Callable, Iterable, Iterator


@contextmanager
def naming(path: Path) -> Iterator[Path]:
    """Name ``path`` in an OSError raised while it is written (an error of a write or a
    close, such as a full disk, carries no file name)."""
    try:
        yield path
    except OSError as err:
        if err.filename is None:
            err.filename = str(path)
        raise


def write_all_or_none(out: Path, write: Callable[[Path], list[Path]],
                      own_names: Iterable[str] = (), made_for_it: bool = False) -> list[Path]:
    """Have ``write(folder)`` write its files into a hidden staging folder inside the
    existing folder ``out``, then move each into ``out`` (renames within one file system);
    return their paths in ``out``.

    The files of ``own_names`` (every file the command can write) that this run did not
    write are then removed, so that ``out`` never mixes two runs' outputs; other files
    there are the user's and are left alone, which is why ``out`` is not swapped whole for
    the staging folder. If writing fails nothing is moved: ``out`` is as it was (and removed
    if ``made_for_it``: made by the caller for this run), and an OSError's ``filename`` is
    the file of ``out`` that could not be written. (A rename failing half-way, which local
    file systems do not do short of a crash, would leave the files moved until then.)
    """
    try:
        staging = Path(tempfile.mkdtemp(prefix=".staging-", dir=out))
    except OSError as err:
        err.filename = str(out)
        _remove_made(out, made_for_it)
        raise
    try:
        paths = _written(out, staging, write)
        for path in paths:
            os.replace(path, out / path.name)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        _remove_made(out, made_for_it)
        raise
    shutil.rmtree(staging, ignore_errors=True)
    names = {path.name for path in paths}
    for name in own_names:
        stale = out / name
        if name not in names and not stale.is_dir():
            stale.unlink(missing_ok=True)
    return [out / path.name for path in paths]


def _written(out: Path, staging: Path, write: Callable[[Path], list[Path]]) -> list[Path]:
    """The files ``write`` wrote into ``staging``, none with a folder in its way in
    ``out``; an OSError about a staged file names its place in ``out``."""
    try:
        paths = write(staging)
        for path in paths:
            if (out / path.name).is_dir():
                raise IsADirectoryError(errno.EISDIR, "a folder of that name is in the way",
                                        str(out / path.name))
        return paths
    except OSError as err:
        if err.filename and Path(err.filename).parent == staging:
            err.filename = str(out / Path(err.filename).name)
        raise


def _remove_made(out: Path, made_for_it: bool) -> None:
    """Remove ``out`` if the caller made it for the failed run (not if it holds a file)."""
    if made_for_it:
        with suppress(OSError):
            out.rmdir()
