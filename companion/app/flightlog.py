"""A flight's log folder read back: the ownship and traffic tracks from the
tlog (what the autopilot sent), the decisions and states from
decisions.jsonl. `companion plot` draws it; `companion replay` re-plans it."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..airspace.airport import Airport, PatternRules, load_airport
from ..link.mavlink import ML, mavutil
from ..link.traffic import ICAO_MAX
from ..link.vehicle import adsb_report
from .records import TLOG, RecordsError, check_planning_header, read_records


@dataclass
class FlightLog:
    folder: Path
    records: list[dict]
    own: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))      # t, east, north, alt
    traffic: dict[str, np.ndarray] = field(default_factory=dict)           # callsign -> (t, e, n, alt)

    @property
    def header(self) -> dict:
        return self.records[0]

    def of_type(self, kind: str) -> list[dict]:
        return [r for r in self.records if r.get("type") == kind]

    @property
    def summary(self) -> dict | None:
        s = self.of_type("summary")
        return s[-1] if s else None

    def airport(self) -> Airport:
        return load_airport(self.header["airport"])

    def rules(self) -> PatternRules:
        return PatternRules.load(self.header["pattern_rules"])

    def state_at(self, t: float) -> str:
        state = "WAITING"
        for r in self.of_type("state"):
            if r["t"] is not None and r["t"] <= t:
                state = r["to"]
        return state

    @staticmethod
    def read(folder: Path, airport: Airport | None = None) -> "FlightLog":
        folder = Path(folder)
        log = FlightLog(folder, read_records(folder))
        check_planning_header(folder, log.header)
        tlog = folder / TLOG
        if tlog.is_file():
            log._read_tlog(tlog, airport or log.airport())
        return log

    def _read_tlog(self, path: Path, airport: Airport) -> None:
        try:
            m = mavutil.mavlink_connection(str(path), dialect="ardupilotmega", robust_parsing=True)
        except Exception as exc:      # pymavlink's errors vary: one clear message
            raise RecordsError(f"{path}: cannot read the tlog ({exc})") from None
        own, traffic = [], {}
        t_now = 0.0
        # positions count only under a 3-D GPS fix: before it ArduPlane sends whatever its EKF has
        # (0, 0 or near it: a picture 6,000 km wide). Those before the first GPS_RAW_INT wait for
        # it (the firmware's first position comes before it); a log without one has every position
        fix, before_gps = None, []
        while True:
            try:
                msg = m.recv_match(type=["GLOBAL_POSITION_INT", "ADSB_VEHICLE", "GPS_RAW_INT"])
            except Exception:         # a tlog cut short by a kill: keep what was read
                break
            if msg is None:
                break
            if msg.get_srcComponent() == ML.MAV_COMP_ID_ONBOARD_COMPUTER:
                continue
            if msg.get_type() == "GPS_RAW_INT":
                if fix is None and msg.fix_type >= 3:
                    own.extend(before_gps)
                fix = int(msg.fix_type)
                continue
            if msg.get_type() == "GLOBAL_POSITION_INT":
                t_now = msg.time_boot_ms / 1000.0
                if (msg.lat == 0 and msg.lon == 0) or (fix is not None and fix < 3):
                    continue
                e, n, alt = airport.frame.to_local(msg.lat * 1e-7, msg.lon * 1e-7, msg.alt / 1000.0)
                (own if fix is not None else before_gps).append((t_now, e, n, alt))
            else:
                r = adsb_report(msg)
                if not (-90 <= r.lat <= 90 and -180 <= r.lon <= 180) or not 0 < r.icao <= ICAO_MAX:
                    continue
                e, n, alt = airport.frame.to_local(r.lat, r.lon, r.alt)
                if math.isfinite(e) and math.hypot(e, n) < 50000:
                    traffic.setdefault(r.callsign or f"{r.icao:06X}", []).append((t_now, e, n, alt))
        m.close()
        if fix is None:
            own = before_gps
        self.own = np.array(own) if own else np.zeros((0, 4))
        self.traffic = {k: np.array(v) for k, v in traffic.items()}

    def closest_traffic(self, field_elevation: float, airborne_m: float = 15.0) -> tuple[str, float] | None:
        """The nearest any traffic came (as the ADS-B reported it), horizontally,
        while both were in the air."""
        if len(self.own) == 0:
            return None
        best = None
        for name, tr in self.traffic.items():
            e = np.interp(tr[:, 0], self.own[:, 0], self.own[:, 1])
            n = np.interp(tr[:, 0], self.own[:, 0], self.own[:, 2])
            z = np.interp(tr[:, 0], self.own[:, 0], self.own[:, 3])
            inside = ((tr[:, 0] >= self.own[0, 0]) & (tr[:, 0] <= self.own[-1, 0])
                      & (z > field_elevation + airborne_m) & (tr[:, 3] > field_elevation + airborne_m))
            if not inside.any():
                continue
            d = np.hypot(tr[inside, 1] - e[inside], tr[inside, 2] - n[inside]).min()
            if best is None or d < best[1]:
                best = (name, float(d))
        return best
