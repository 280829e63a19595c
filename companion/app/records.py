"""A flight's records in its log folder:

    decisions.jsonl  one JSON record per line: a header (what flew, with which
                     files), every state change, failsafe, mode change,
                     event and decision (with its full scene), status every
                     few seconds, and a closing summary; flushed at every
                     record, so a killed companion loses nothing written
    flight.tlog      every MAVLink message in and out (pymavlink reads it)
    summary.json     the outcome (written at the end)
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path

from ..errors import CompanionError

DECISIONS = "decisions.jsonl"
TLOG = "flight.tlog"
SUMMARY = "summary.json"


# the files a flight planned with, named in its header (plot and replay load them again)
HEADER_FILES = ("airport", "pattern_rules", "planner_params", "aircraft")


class RecordsError(CompanionError, ValueError):
    """A log folder or its records cannot be read."""


class DecisionLog:
    def __init__(self, folder: Path):
        folder.mkdir(parents=True, exist_ok=True)
        self.path = folder / DECISIONS
        self._fh = self.path.open("a", buffering=1)    # line-buffered: each record reaches the OS at once
        self.t0 = time.monotonic()

    def write(self, record: dict) -> None:
        record = dict(record, wall_s=round(time.monotonic() - self.t0, 3))
        self._fh.write(json.dumps(record, separators=(",", ":")) + "\n")
        self._fh.flush()

    def sync(self) -> None:
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()


def read_records(folder: Path) -> list[dict]:
    """Every record of a log folder's decisions.jsonl; a truncated last line
    (a killed process) is skipped, any other bad line named."""
    path = Path(folder) / DECISIONS
    if not path.is_file():
        raise RecordsError(f"{folder}: no {DECISIONS} (is this a companion log folder?)")
    try:
        lines = path.read_text().splitlines()
    except UnicodeDecodeError:
        raise RecordsError(f"{path}: not a text file (JSON lines expected)") from None
    out = []
    for i, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError as exc:
            if i == len(lines):
                break                        # the line a kill cut short
            raise RecordsError(f"{path}: line {i}: not JSON ({exc.msg})") from None
        if not isinstance(rec, dict) or "type" not in rec:
            raise RecordsError(f"{path}: line {i}: not a record (no 'type')")
        out.append(rec)
    if not out or out[0].get("type") != "header":
        raise RecordsError(f"{path}: does not start with a header record")
    return out


def check_planning_header(folder: Path, header: dict) -> dict:
    """The header of a flight to plan again (replay) or draw (plot): the files
    it planned with named, as text; a clear error naming the key if not."""
    path = Path(folder) / DECISIONS
    for key in HEADER_FILES:
        if not isinstance(header.get(key), str) or not header[key]:
            raise RecordsError(f"{path}: line 1: the header's {key!r} must name a file, got {header.get(key)!r}")
    if header.get("costmap") is not None and not isinstance(header["costmap"], str):
        raise RecordsError(f"{path}: line 1: the header's 'costmap' must name a file or be null, "
                           f"got {header['costmap']!r}")
    for key in ("planner", "own_id"):
        if not isinstance(header.get(key), str):
            raise RecordsError(f"{path}: line 1: the header's {key!r} must be text, got {header.get(key)!r}")
    return header
