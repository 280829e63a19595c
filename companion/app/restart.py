"""After a crash: the flight a killed companion left unfinished.

A companion killed mid-flight (kill -9, a crash, the power) leaves its log
folder without a summary.json, and its decisions.jsonl intact up to the
last record (each is flushed as written); one stopped by a signal while
flying (`systemctl restart`) leaves a summary that says so. The restarted process, started
again on the same link (by systemd, or by hand), reads that folder to learn
where the flight was: its state, runway and the last vehicle second. The
loop then checks against the vehicle that it is the same flight (its clock
carried on) before resuming or standing by (`[engagement] after_restart`).
"""
from __future__ import annotations

import json
import logging
import time
from pathlib import Path

from .loop import PreviousFlight
from .records import DECISIONS, SUMMARY, RecordsError, read_records

log = logging.getLogger(__name__)


def unfinished_flight(root: Path, url: str, exclude: Path, max_age_s: float) -> PreviousFlight | None:
    """The newest flight folder under `root` (other than `exclude`) that was
    connected to `url`, has no summary (its process never ended cleanly)
    and was written to in the last `max_age_s` wall seconds."""
    try:
        candidates = [p for p in root.iterdir() if p.is_dir() and p.resolve() != exclude.resolve()
                      and (p / DECISIONS).is_file() and _left_in_flight(p)]
    except OSError:
        return None
    now = time.time()
    candidates = [p for p in candidates if now - (p / DECISIONS).stat().st_mtime <= max_age_s]
    for folder in sorted(candidates, key=lambda p: (p / DECISIONS).stat().st_mtime, reverse=True):
        if _connected_to(folder) != url:      # the header alone: a flight's records can be megabytes
            continue
        try:
            records = read_records(folder)
        except (RecordsError, OSError) as exc:
            log.warning("unfinished flight %s not readable: %s", folder, exc)
            continue
        return previous_flight(folder, records)
    return None


def _connected_to(folder: Path) -> str | None:
    try:
        with (folder / DECISIONS).open() as fh:
            header = json.loads(fh.readline())
    except (OSError, ValueError):
        return None
    return header.get("connect") if isinstance(header, dict) and header.get("type") == "header" else None


def _left_in_flight(folder: Path) -> bool:
    try:
        summary = json.loads((folder / SUMMARY).read_text())
    except FileNotFoundError:
        return True                      # killed: it never wrote one
    except (OSError, ValueError):
        return False
    return (isinstance(summary, dict) and str(summary.get("stopped_by", "")).startswith("SIG")
            and summary.get("state") in ("FLYING", "LANDING", "FAILSAFE"))


def previous_flight(folder: Path, records: list[dict]) -> PreviousFlight | None:
    """Where the records of a flight leave it: None if it never flew."""
    state, runway, last_t = None, None, None
    for r in records:
        if r.get("type") == "state":
            state = r.get("to")
        elif r.get("type") == "reference":
            runway = r.get("runway")
        if isinstance(r.get("t"), (int, float)):
            last_t = float(r["t"])
    if state == "FAILSAFE":            # where it was before the failsafe is what counts
        states = [r for r in records if r.get("type") == "state"]
        state = states[-1].get("from") if states else None
    if state not in ("FLYING", "LANDING") or runway is None or last_t is None:
        return None
    return PreviousFlight(str(folder), state, runway, last_t)
