"""The sweep directory: the one owner of its names and formats (docs/sweeps.md).

``OUT/sweep.toml`` (the resolved definition), ``OUT/cases/<case id>/`` (each an ordinary run
directory, :class:`~phagompi.io.rundir.RunDirectory`, plus ``case.json``: status, message, wall
time) and ``OUT/summary.csv`` (one row per case: the case id, the varied keys, then
:data:`SUMMARY_TAIL`).  Serial: the writers are called on one rank.
"""

from __future__ import annotations

import csv
import fcntl
import json
import os
from pathlib import Path

from phagompi.core.errors import InputError
from phagompi.io.rundir import RunDirectory

#: The words of a case's status, in the order a report counts them.
STATUSES = ("done", "failed", "unstable", "interrupted", "running", "pending")
#: The columns of summary.csv after the case id and the varied keys.
SUMMARY_TAIL = ["status", "t_end", "A_final", "A_inf", "A_inf_err", "A_inf_flag", "t_half",
                "P_max", "t_P_max", "dx", "n", "symmetry", "worst_tail", "wall_s", "dir",
                "message"]
#: The statuses of a finished case: what a committed table keeps and a later sweep skips.
FINISHED = ("done", "unstable")


def write_atomic(path, text):
    """Write ``text`` to ``path`` through a temporary file beside it (unique per process)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_csv_atomic(path, rows, columns):
    """Write rows {column: text} as CSV to ``path`` through a temporary file beside it."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns)
        w.writeheader()
        w.writerows(rows)
    os.replace(tmp, path)


class CaseDirectory(RunDirectory):
    """A sweep case: a run directory plus ``case.json``."""

    INFO = "case.json"

    @property
    def info_path(self):
        return self.path / self.INFO

    def info(self):
        """case.json as a dict ({} when absent or unreadable)."""
        try:
            return json.loads(self.info_path.read_text())
        except (OSError, ValueError):
            return {}

    def write_info(self, record):
        self.path.mkdir(parents=True, exist_ok=True)
        write_atomic(self.info_path, json.dumps(record, indent=1))

    def clear_info(self):
        self.info_path.unlink(missing_ok=True)

    def case_status(self):
        """done, failed, unstable, interrupted, running or pending, and a message."""
        info = self.info()
        run_status = self.status()
        if info.get("status") == "failed":
            return "failed", info.get("message", "")
        if run_status in ("done", "unstable", "interrupted", "running"):
            msg = self.stop_reason() if run_status in ("unstable", "interrupted") else ""
            return run_status, msg
        if info.get("status") == "running":
            return "running", ""
        return "pending", ""

    def scene_t_end(self):
        """time.t_end of the case's scene.toml, or None when it cannot be read."""
        try:
            return float(self.read_scene()["time"]["t_end"])
        except (OSError, ValueError, KeyError, InputError):
            return None


class SweepDirectory:
    """The files of one sweep's output directory."""

    DEFINITION = "sweep.toml"
    CASES = "cases"
    SUMMARY = "summary.csv"

    def __init__(self, path):
        self.path = Path(path)

    @property
    def definition(self):
        return self.path / self.DEFINITION

    @property
    def summary_path(self):
        return self.path / self.SUMMARY

    def case(self, case_id):
        return CaseDirectory(self.path / self.CASES / case_id)

    def case_relative(self, case_id):
        """The case's directory relative to the sweep's (the summary's ``dir`` column)."""
        return str(Path(self.CASES) / case_id)

    def write_definition(self, text):
        (self.path / self.CASES).mkdir(parents=True, exist_ok=True)
        write_atomic(self.definition, text)

    def write_summary(self, rows, varied):
        """Rewrite summary.csv (atomically) from rows {column: text}."""
        write_csv_atomic(self.summary_path, rows, ["case", *varied, *SUMMARY_TAIL])

    @staticmethod
    def read_table(path):
        """{case id: row} of a committed table (a summary.csv-shaped file kept elsewhere, e.g.
        in the repository); {} when the file does not exist."""
        path = Path(path)
        if not path.is_file():
            return {}
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            if "case" not in (reader.fieldnames or []) or "status" not in reader.fieldnames:
                raise InputError(f"{path}: needs the columns case ... status (a sweep table)")
            return {r["case"]: r for r in reader}

    @classmethod
    def merge_table(cls, path, rows, order, varied):
        """Put the finished ``rows`` (status in FINISHED) into the table at ``path``, replacing a
        case's earlier row, in the sweep's case ``order`` (atomically); returns the count."""
        lock = Path(path).with_name(f".{Path(path).name}.lock")
        with open(lock, "w") as held:
            fcntl.flock(held, fcntl.LOCK_EX)        # two groups' leaders may merge at once
            return cls._merge(path, rows, order, varied)

    @classmethod
    def _merge(cls, path, rows, order, varied):
        table = cls.read_table(path)
        new = [r for r in rows if r["status"] in FINISHED]
        for r in new:
            table[r["case"]] = r
        rank = {cid: i for i, cid in enumerate(order)}
        out = sorted(table.values(), key=lambda r: rank.get(r["case"], len(rank)))
        columns = ["case", *varied, *SUMMARY_TAIL]
        write_csv_atomic(path, [{c: r.get(c, "") for c in columns} for r in out], columns)
        return len(new)

    @classmethod
    def holds_summary(cls, path):
        return (Path(path) / cls.SUMMARY).is_file()

    @classmethod
    def read_summary(cls, source):
        """(rows, varied keys) of a summary.csv (or of the sweep directory holding it)."""
        path = Path(source)
        path = path / cls.SUMMARY if path.is_dir() else path
        if not path.is_file():
            raise InputError(f"{source}: no {cls.SUMMARY} (not a sweep directory)")
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            rows, cols = list(reader), reader.fieldnames or []
        if "case" not in cols or "status" not in cols:
            raise InputError(f"{path}: needs the columns case ... status")
        return rows, cols[cols.index("case") + 1:cols.index("status")]


class ConvergenceDirectory:
    """The files of a convergence study (``phagompi converge``): ``converge.json`` (the
    definition: scene source, overrides, spacings), one run directory per spacing
    (``dx<value>/``), ``converge.csv`` (the error table) and ``converge.png``."""

    DEFINITION = "converge.json"
    TABLE = "converge.csv"
    FIGURE = "converge.png"

    def __init__(self, path):
        self.path = Path(path)

    @property
    def definition(self):
        return self.path / self.DEFINITION

    @property
    def table_path(self):
        return self.path / self.TABLE

    @property
    def figure_path(self):
        return self.path / self.FIGURE

    def case(self, dx):
        return RunDirectory(self.path / f"dx{dx:.6g}")

    def read_definition(self):
        """The stored definition, or None when there is none yet."""
        try:
            return json.loads(self.definition.read_text())
        except FileNotFoundError:
            return None
        except (OSError, ValueError) as exc:
            raise InputError(f"{self.definition}: unreadable ({exc})") from None

    def write_definition(self, record):
        self.path.mkdir(parents=True, exist_ok=True)
        write_atomic(self.definition, json.dumps(record, indent=1, sort_keys=True))

    def write_table(self, rows, columns):
        write_csv_atomic(self.table_path, rows, columns)
