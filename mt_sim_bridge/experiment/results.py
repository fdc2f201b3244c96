"""The results folder of a sweep: rows that survive interruption, and resumption (pure).

Layout (README.md, "Experiments", the shared results schema): ``spec.yaml`` (the spec in
force), ``trials.csv`` and ``trials.jsonl`` (one row per finished trial, appended and
``fsync``-ed as it ends), ``v_open.json`` (the flat-ground reference per gait and N,
rewritten atomically after each reference) and ``bags/<trial_id>/`` (written as
``bags/.<trial_id>.partial/`` and renamed when complete).

A trial is done when its row is in both tables. :meth:`ResultsDir.prepare` makes a folder
ready to (re)start: it refuses a folder that holds another spec's results, drops a last
line cut short by a kill, keeps in each table only the rows of trials present in both (a
kill between the two appends leaves a row in one only), and removes partial bags, so the
run redoes exactly the trials that have no row.
"""
from __future__ import annotations

import csv
import io
import json
import os
import shutil
from pathlib import Path

from mt_robot.contract.paramfile import NotText, read_text
from mt_sim_bridge.experiment.measure import BAGS
from mt_sim_bridge.experiment.spec import Spec, periods_to_column

SPEC_FILE, CSV_FILE, JSONL_FILE, V_OPEN_FILE = ("spec.yaml", "trials.csv", "trials.jsonl",
                                                "v_open.json")
HEAD_COLUMNS = ("spec_hash", "trial_id", "gait", "n_modules", "rugosity", "seed",
                "distribution", "outcome", "periods_run", "run_up_periods", "distance")
TAIL_COLUMNS = ("b_hat", "b_hat_low", "b_hat_high", "tau_u_ratio_mean", "v_open",
                "speed_bl_per_cycle", "v_over_v_open_mean", "lateral_drift",
                "heading_change", "past_limit_max", "past_limit_share", "body_load_share",
                "wall_s", "cpu_s", "bag")
#: Columns added to trials.csv since a spec's results could first be written: a folder
#: whose header lacks them resumes (its finished rows keep those cells empty).
LATER_COLUMNS = ("past_limit_max", "past_limit_share", "body_load_share")


class ResultsError(ValueError):
    """The folder cannot take this spec's results; the message is one line."""


def columns(spec: Spec) -> list[str]:
    """The trials.csv columns of ``spec``, in order."""
    return [*HEAD_COLUMNS, *(periods_to_column(d) for d in spec.distances), *TAIL_COLUMNS]


def v_open_key(gait: str, n_modules: int) -> str:
    return f"{gait}/{n_modules}"


class ResultsDir:
    """The results folder ``out`` of ``spec``."""

    def __init__(self, out: str | Path, spec: Spec):
        self.out = Path(out)
        self.spec = spec
        self.spec_hash = spec.hash()
        self.columns = columns(spec)

    def prepare(self) -> set[str]:
        """Make the folder ready (see the module docstring); returns the ids of the trials
        done. Raises :class:`ResultsError` if it holds another spec's results."""
        spec_path = self.out / SPEC_FILE
        if spec_path.exists() and spec_path.read_text(encoding="utf-8") != \
                self.spec.canonical():
            raise ResultsError(
                f"{self.out} holds the results of another spec ({spec_path} differs from spec "
                f"{self.spec.name!r}, hash {self.spec_hash}); choose another --out")
        self.out.mkdir(parents=True, exist_ok=True)
        (self.out / BAGS).mkdir(exist_ok=True)
        rows = self._csv_rows()
        foreign = sorted({row["spec_hash"] for row in rows} - {self.spec_hash})
        if foreign:
            raise ResultsError(f"{self.out / CSV_FILE} holds rows of spec hash {foreign[0]}, "
                               f"not {self.spec_hash}; choose another --out")
        _write_atomically(spec_path, self.spec.canonical())   # only once the rows agree
        documents = {}
        for document in self._jsonl_documents():
            documents.setdefault(document.get("trial_id"), document)
        done = [documents[row["trial_id"]] for row in rows if row["trial_id"] in documents]
        self._rewrite(done)
        for partial in (self.out / BAGS).glob(".*.partial"):
            shutil.rmtree(partial)
        return {document["trial_id"] for document in done}

    def append(self, fields: dict) -> None:
        """Append a finished trial's row to both tables, each flushed to disk."""
        document = {"spec_hash": self.spec_hash, **fields}
        _append_line(self.out / JSONL_FILE, json.dumps(document) + "\n")
        _append_line(self.out / CSV_FILE, self._csv_line(document))

    def v_open(self) -> dict[str, dict]:
        """The flat-ground references measured so far, by ``<gait>/<N>``."""
        path = self.out / V_OPEN_FILE
        return json.loads(path.read_text(encoding="utf-8")) if path.exists() else {}

    def save_v_open(self, gait: str, n_modules: int, reference: dict) -> None:
        """Add one reference to ``v_open.json`` (rewritten atomically)."""
        references = {**self.v_open(), v_open_key(gait, n_modules): reference}
        _write_atomically(self.out / V_OPEN_FILE, json.dumps(references, indent=1,
                                                             sort_keys=True) + "\n")

    def _csv_line(self, document: dict) -> str:
        buffer = io.StringIO()
        csv.writer(buffer, lineterminator="\n").writerow(
            [_cell(document.get(column)) for column in self.columns])
        return buffer.getvalue()

    def _lines(self, name: str) -> list[str]:
        """The complete lines of the table ``name``; ResultsError when it is not UTF-8
        (nothing is rewritten then: the user decides what the damaged file is worth)."""
        path = self.out / name
        try:
            return _complete_lines(path)
        except NotText as err:
            raise ResultsError(f"{path}: {err}; move it away or choose another --out") \
                from None

    def _csv_rows(self) -> list[dict]:
        lines = self._lines(CSV_FILE)
        if not lines:
            return []
        header, *body = list(csv.reader(lines))
        missing = set(LATER_COLUMNS) - set(header)   # a folder from before they were added
        if header != [c for c in self.columns if c not in missing]:
            raise ResultsError(f"{self.out / CSV_FILE} has other columns than spec "
                               f"{self.spec.name!r}; choose another --out")
        return [dict(zip(header, row)) for row in body if len(row) == len(header)]

    def _jsonl_documents(self) -> list[dict]:
        documents = []
        for line in self._lines(JSONL_FILE):
            try:
                documents.append(json.loads(line))
            except json.JSONDecodeError:
                continue   # cannot happen for a complete line; a torn one is skipped
        return documents

    def _rewrite(self, documents: list[dict]) -> None:
        """Both tables anew from ``documents``, the csv's rows from the documents too (a
        folder written before a fix of a cell's text reads right once resumed)."""
        header = io.StringIO()
        csv.writer(header, lineterminator="\n").writerow(self.columns)
        _write_atomically(self.out / CSV_FILE, header.getvalue() + "".join(
            self._csv_line(document) for document in documents))
        _write_atomically(self.out / JSONL_FILE, "".join(
            json.dumps(document) + "\n" for document in documents))


def read_rows(out: str | Path) -> list[dict]:
    """The rows of ``out/trials.jsonl`` (every field, lists included)."""
    path = Path(out) / JSONL_FILE
    return [json.loads(line) for line in _complete_lines(path)]


def _cell(value) -> str:
    """A CSV cell: empty for None, full precision for floats (``repr`` of the plain float:
    numpy 2 writes its own scalars as ``np.float64(...)``, which is not a number)."""
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(float(value))
    return str(value)


def _complete_lines(path: Path) -> list[str]:
    """The newline-terminated lines of ``path`` (a last line cut short is left out);
    OSError, or NotText when it is not UTF-8."""
    if not path.exists():
        return []
    text = read_text(path)
    return text.splitlines(keepends=True)[:text.count("\n")]


def _append_line(path: Path, line: str) -> None:
    with open(path, "a", encoding="utf-8") as stream:
        stream.write(line)
        stream.flush()
        os.fsync(stream.fileno())


def _write_atomically(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w", encoding="utf-8") as stream:
        stream.write(text)
        stream.flush()
        os.fsync(stream.fileno())
    tmp.replace(path)
