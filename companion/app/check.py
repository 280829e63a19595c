"""`companion check --connect URL`: the pre-flight check. It listens to the
autopilot as the companion would (same identity, same stream requests),
asks for the parameters that matter, and prints one PASS / WARN / FAIL line
per item. Exit 0 when nothing failed.

FAIL is what would make the companion fly blind or not at all (no link,
not a plane, no position or vehicle clock, the ADS-B receiver off or
refusing to forward); WARN is what a crew should know but may accept (not
armed yet, no traffic in range, ArduPlane's own ADS-B avoidance off as an
independent backstop, parameters the autopilot did not report).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable

from ..aircraft import ApproachProfile
from ..airspace.airport import load_airport
from ..link.mavlink import ML, PLANE_MODE_NAMES
from ..link.vehicle import COMPANION_COMPONENT, PLANE_TYPES, LinkConfig, MavlinkVehicle
from .config import CompanionConfig

# ArduPlane up to 4.6 names the system id SYSID_THISMAV and the ADS-B rates SRn_ADSB; 4.7 MAV_SYSID
# and MAVn_ADSB (n from 1). Asked for both; a firmware answers with the names it has.
SYSID_PARAMS = ("MAV_SYSID", "SYSID_THISMAV")
ADSB_RATE_PARAMS = tuple(f"SR{n}_ADSB" for n in range(7)) + tuple(f"MAV{n}_ADSB" for n in range(1, 11))
LANDING_PARAMS = ("MIS_RESTART", "TECS_LAND_ARSPD")
GUIDED_PARAM = "GUIDED_P"          # exists only where the GUIDED slew commands 43000-43002 are compiled in
PARAMS = (SYSID_PARAMS + ("ADSB_TYPE", "ADSB_ICAO_ID", "ADSB_LIST_RADIUS", "AVD_ENABLE") + ADSB_RATE_PARAMS
          + LANDING_PARAMS
          + (GUIDED_PARAM, "ARSPD_TYPE", "ARSPD_USE", "FLTMODE_GCSBLOCK", "CWD_ENABLE", "CWD_TIMEOUT", "CWD_ACTION"))
# FLTMODE_GCSBLOCK's bits (ArduPlane/system.cpp gcs_mode_enabled): the modes the companion asks for
GCSBLOCK_BITS = {"AUTO": 9, "LOITER": 10, "GUIDED": 13}
FAR_FROM_AIRPORT_M = 30000.0     # farther than this from the configured airport: the wrong config?
SETTLE_S = 3.0                   # after the requests, listen at least this long for the answers


@dataclass(frozen=True)
class Item:
    name: str
    status: str          # PASS | WARN | FAIL
    detail: str


def listen(url: str, cfg: CompanionConfig, listen_s: float, clock: Callable[[], float] = time.monotonic):
    """Connect, heartbeat as the companion, ask for the streams and the
    parameters, and listen up to `listen_s` (less once every answer is in)."""
    airport = load_airport(cfg.airport)
    link = MavlinkVehicle(LinkConfig(url, system=cfg.system_id, target_system=cfg.target_system,
                                     ack_timeout_s=cfg.ack_timeout_s, retries=cfg.command_retries,
                                     altitude_lead_s=cfg.altitude_lead_s,
                                     signing_key=cfg.signing_key), airport.frame, airport.field_elevation, cfg.traffic)
    t0, asked_at, beat = clock(), None, -math.inf
    try:
        while clock() - t0 < listen_s:
            link.poll(0.05)
            now = clock()
            if link.target is not None and asked_at is None:
                link.request_streams()
                link.request_params(PARAMS)
                asked_at = now
            if now - beat >= 1.0:
                link.heartbeat(ML.MAV_STATE_STANDBY)
                beat = now
            if asked_at is not None and now - asked_at >= SETTLE_S and _all_in(link):
                break
    finally:
        link.close()
    return link, airport, clock() - t0


def _all_in(link: MavlinkVehicle) -> bool:
    return (link.heard["SYSTEM_TIME"] >= 2 and link.ownship.fix is not None and link.heard["ADSB_VEHICLE"] > 0
            and any(p in link.params for p in SYSID_PARAMS)
            and all(p in link.params for p in ("ADSB_TYPE", "AVD_ENABLE", GUIDED_PARAM, "MIS_RESTART",
                                                 "ARSPD_TYPE", "CWD_ENABLE")))


def _param(link: MavlinkVehicle, names) -> tuple[str, float] | tuple[None, None]:
    """The first of `names` the autopilot reported, with its value."""
    for n in names:
        if n in link.params:
            return n, link.params[n]
    return None, None


def evaluate(link: MavlinkVehicle, airport, cfg: CompanionConfig, url: str, listened_s: float) -> list[Item]:
    if link.target is None:
        why = f"no autopilot heartbeat in {listened_s:.0f} s on {url}"
        return [Item("link", "FAIL", why)] + [Item(n, "FAIL", "no link") for n in
                                              ("vehicle", "position", "vehicle clock", "ADS-B")]
    items = [Item("link", "PASS", f"autopilot system {link.target[0]} component {link.target[1]}, "
                                  f"{link.heard['HEARTBEAT']} heartbeats in {listened_s:.0f} s; "
                                  f"the companion is {link.conn.mav.srcSystem}/{COMPANION_COMPONENT}")]
    sysid_name, sysid = _param(link, SYSID_PARAMS)
    if sysid is not None and int(sysid) != link.target[0]:
        items.append(Item("system id", "FAIL", f"{sysid_name} = {sysid:.0f}, heartbeats from {link.target[0]}"))
    elif cfg.target_system and cfg.target_system != link.target[0]:
        items.append(Item("system id", "FAIL", f"the config wants system {cfg.target_system}"))
    else:
        items.append(Item("system id", "PASS", f"{link.target[0]}" + (f" ({sysid_name})" if sysid is not None
                                                                       else " (MAV_SYSID / SYSID_THISMAV not reported)")))
    items.append(_guided(link))
    items.append(_vehicle(link))
    items.append(_position(link, airport))
    items.append(_clock(link))
    items.append(Item("wind", "PASS", "the autopilot's estimate arrives") if link.wind_en is not None else
                 Item("wind", "WARN", "no WIND message: the planner assumes calm air"))
    items.extend(_adsb(link, cfg))
    items.extend(_landing(link, cfg))
    items.append(_watchdog(link))
    stats = link.commander.stats.as_dict()
    refused = {k: n for k, n in stats["results"].items() if not k.endswith("ACCEPTED")}
    refused.update({f"{k} unanswered": n for k, n in stats["timeouts"].items()})
    accepted = sum(n for k, n in stats["results"].items() if k.endswith("ACCEPTED"))
    items.append(Item("stream requests", "PASS" if not refused else "FAIL",
                      f"{accepted} accepted" if not refused else f"refused or unanswered: {refused}"))
    return items


def _vehicle(link: MavlinkVehicle) -> Item:
    hb_type = link.vehicle_type
    name = ML.enums["MAV_TYPE"][hb_type].name if hb_type in ML.enums["MAV_TYPE"] else str(hb_type)
    if hb_type not in PLANE_TYPES:
        return Item("vehicle", "FAIL", f"{name}: the companion flies ArduPlane (a fixed wing)")
    mode = link.mode or "unknown"
    if link.mode not in PLANE_MODE_NAMES.values():
        return Item("vehicle", "WARN", f"{name}, mode {mode} (not an ArduPlane mode name)")
    if not link.armed:
        return Item("vehicle", "WARN", f"{name}, mode {mode}, not armed (it engages only in flight)")
    return Item("vehicle", "PASS", f"{name}, mode {mode}, armed")


def _position(link: MavlinkVehicle, airport) -> Item:
    fix = link.ownship.fix
    if fix is None:
        return Item("position", "FAIL", "no GLOBAL_POSITION_INT")
    gps = ""
    if link.gps is not None:
        fix_type, sats = link.gps
        gps = f"GPS fix type {fix_type}, {sats} satellites; "
        if fix_type < 3:
            return Item("position", "FAIL", gps + "no 3D fix")
    far = math.hypot(fix.east, fix.north)
    where = f"{far / 1000:.1f} km from {airport.icao}, {fix.alt - airport.field_elevation:.0f} m above it"
    if far > FAR_FROM_AIRPORT_M:
        return Item("position", "WARN", gps + where + ": the configured airport?")
    return Item("position", "PASS", gps + where)


def _clock(link: MavlinkVehicle) -> Item:
    n = link.heard["SYSTEM_TIME"]
    if link.vehicle_time is None:
        return Item("vehicle clock", "FAIL", "no vehicle time (SYSTEM_TIME or positions)")
    if n < 2:
        return Item("vehicle clock", "WARN", f"at {link.vehicle_time:.0f} s, but SYSTEM_TIME seen {n} times: "
                                             "the companion ticks on positions")
    return Item("vehicle clock", "PASS", f"at {link.vehicle_time:.0f} s, SYSTEM_TIME {n} times")


def _guided(link: MavlinkVehicle) -> Item:
    """43000-43002 exist only where AP_PLANE_OFFBOARD_GUIDED_SLEW_ENABLED is
    compiled in (not on 1 MB-flash boards); GUIDED_P comes with them."""
    if GUIDED_PARAM in link.params:
        return Item("GUIDED targets", "PASS", f"{GUIDED_PARAM} reported: 43000-43002 are in this firmware")
    return Item("GUIDED targets", "FAIL", f"{GUIDED_PARAM} not reported: this firmware may lack the GUIDED slew "
                "commands 43000-43002 (compiled out on 1 MB-flash boards); fly a board with 2 MB of flash")


def _landing(link: MavlinkVehicle, cfg: CompanionConfig) -> list[Item]:
    p = link.params
    items = []
    restart = p.get("MIS_RESTART")
    if restart is None:
        items.append(Item("MIS_RESTART", "WARN", "not reported; set MIS_RESTART = 0"))
    elif restart >= 1:
        items.append(Item("MIS_RESTART", "WARN", "1: AUTO starts the landing mission at item 1 (3 km out); the "
                                                 "companion puts it back on the fix ahead, but set MIS_RESTART = 0"))
    else:
        items.append(Item("MIS_RESTART", "PASS", "0: AUTO flies from the item the handover makes current"))
    arspd_type, arspd_use = p.get("ARSPD_TYPE"), p.get("ARSPD_USE")
    if arspd_type is None:
        items.append(Item("airspeed sensor", "WARN", "ARSPD_TYPE not reported"))
    elif arspd_type == 0 or arspd_use == 0:
        what = "ARSPD_TYPE = 0 (no sensor)" if arspd_type == 0 else "ARSPD_USE = 0 (the sensor not used)"
        items.append(Item("airspeed sensor", "FAIL", f"{what}: 43000 is accepted but TECS flies without "
                          "airspeed, so the companion's speed targets do nothing; fit a sensor, ARSPD_USE = 1"))
    else:
        items.append(Item("airspeed sensor", "PASS", f"ARSPD_TYPE = {arspd_type:.0f}, used"))
    block = p.get("FLTMODE_GCSBLOCK")
    if block is None:
        items.append(Item("FLTMODE_GCSBLOCK", "WARN", "not reported (4.5+ can refuse mode changes from MAVLink)"))
    else:
        blocked = [m for m, bit in GCSBLOCK_BITS.items() if int(block) & (1 << bit)]
        needed = [m for m in blocked if m in ("GUIDED", "AUTO")]
        if needed:
            items.append(Item("FLTMODE_GCSBLOCK", "FAIL", f"{int(block)} blocks {', '.join(needed)}: the companion "
                              f"cannot {'engage' if 'GUIDED' in needed else 'hand over to the landing'}; clear "
                              f"bit{'s' if len(needed) > 1 else ''} {', '.join(str(GCSBLOCK_BITS[m]) for m in needed)}"))
        elif blocked:
            items.append(Item("FLTMODE_GCSBLOCK", "WARN", f"{int(block)} blocks LOITER: the companion cannot stand "
                                                          f"by in it; clear bit {GCSBLOCK_BITS['LOITER']}"))
        else:
            items.append(Item("FLTMODE_GCSBLOCK", "PASS", f"{int(block)}: GUIDED, AUTO and LOITER allowed"))
    land = p.get("TECS_LAND_ARSPD")
    want = ApproachProfile.load(cfg.aircraft).approach_speed
    if land is None:
        items.append(Item("TECS_LAND_ARSPD", "WARN", "not reported"))
    elif land < 0:
        items.append(Item("TECS_LAND_ARSPD", "WARN", f"{land:g}: the approach is flown at (AIRSPEED_CRUISE + "
                          f"AIRSPEED_MIN) / 2; set it to the aircraft's approach speed, {want:.0f} m/s"))
    elif abs(land - want) > 3.0:
        items.append(Item("TECS_LAND_ARSPD", "WARN", f"{land:g} m/s; the aircraft file approaches at {want:.0f} m/s "
                          "(the stabilised-approach gate judges that speed)"))
    else:
        items.append(Item("TECS_LAND_ARSPD", "PASS", f"{land:g} m/s, the aircraft file's approach speed"))
    return items


def _watchdog(link: MavlinkVehicle) -> Item:
    """ArduPlane has no companion-loss failsafe of its own: the Lua script's."""
    p = link.params
    if "CWD_ENABLE" not in p:
        return Item("companion watchdog", "WARN", "none: a companion that dies leaves the aircraft on its last "
                    "GUIDED targets; install params/ardupilot/companion_watchdog.lua (SCR_ENABLE = 1)")
    if not p["CWD_ENABLE"]:
        return Item("companion watchdog", "WARN", "CWD_ENABLE = 0: the script is installed but off")
    action = PLANE_MODE_NAMES.get(int(p.get("CWD_ACTION", 12)), f"mode {p.get('CWD_ACTION')}")
    return Item("companion watchdog", "PASS", f"{action} after {p.get('CWD_TIMEOUT', 0):g} s in GUIDED "
                "without the companion's heartbeat")


def _adsb(link: MavlinkVehicle, cfg: CompanionConfig) -> list[Item]:
    p = link.params
    kind = p.get("ADSB_TYPE")
    heard = link.heard["ADSB_VEHICLE"]
    rates = {k: v for k, v in p.items() if k in ADSB_RATE_PARAMS}
    rate_note = (", ".join(f"{k} = {v:.0f}" for k, v in sorted(rates.items())) if rates
                 else "SRn_ADSB / MAVn_ADSB not reported (the companion asks for the rate itself)")
    tracks = len(link.traffic.tracks)
    if kind is not None and kind == 0:
        adsb = Item("ADS-B", "FAIL", "ADSB_TYPE = 0: the receiver is off, the companion would not see traffic")
    elif heard:
        adsb = Item("ADS-B", "PASS", f"{heard} ADSB_VEHICLE, {tracks} targets tracked; " + rate_note)
    elif rates and all(v == 0 for v in rates.values()):
        adsb = Item("ADS-B", "FAIL", f"nothing forwarded and {rate_note}")
    else:
        adsb = Item("ADS-B", "WARN", "no ADSB_VEHICLE heard (no traffic in range?); "
                    + ("ADSB_TYPE not reported; " if kind is None else f"ADSB_TYPE = {kind:.0f}; ") + rate_note)
    avd = p.get("AVD_ENABLE")
    if avd is None:
        backstop = Item("AVD_ENABLE", "WARN", "not reported")
    elif avd >= 1:
        backstop = Item("AVD_ENABLE", "PASS", "ArduPlane's own ADS-B avoidance is on, an independent backstop")
    else:
        backstop = Item("AVD_ENABLE", "WARN", "0: no independent backstop (ArduPlane's ADS-B avoidance off)")
    radius = p.get("ADSB_LIST_RADIUS")
    extra = []
    if radius is not None and radius < cfg.traffic.max_range_m:
        extra.append(Item("ADSB_LIST_RADIUS", "WARN", f"{radius:.0f} m: the autopilot forwards no target farther; "
                          f"the companion plans with traffic out to {cfg.traffic.max_range_m:.0f} m: set it to that"))
    icao = p.get("ADSB_ICAO_ID")
    if cfg.traffic.own_icao:
        own = Item("own address", "PASS", f"{cfg.traffic.own_icao:06X} (the config's own_icao)")
    elif icao is not None and icao > 0:
        own = Item("own address", "PASS", f"ADSB_ICAO_ID = {int(icao):06X}: the ownship's own reports are dropped")
    else:
        own = Item("own address", "WARN", f"ADSB_ICAO_ID = {'not reported' if icao is None else f'{icao:g}'} and no "
                   "[traffic] own_icao: set own_icao to the transponder's address, or echoes of the ownship "
                   "(TIS-B, ADS-R) are taken for traffic")
    return [adsb, *extra, backstop, own]


def table(items: list[Item]) -> str:
    width = max(len(i.name) for i in items)
    lines = [f"{i.status:4}  {i.name:<{width}}  {i.detail}" for i in items]
    failed = sum(i.status == "FAIL" for i in items)
    warned = sum(i.status == "WARN" for i in items)
    lines.append(f"check: {'FAILED' if failed else 'passed'} ({failed} failed, {warned} warnings)")
    return "\n".join(lines)


def check(url: str, cfg: CompanionConfig, listen_s: float = 10.0) -> tuple[int, str]:
    link, airport, listened = listen(url, cfg, listen_s)
    items = evaluate(link, airport, cfg, url, listened)
    return (1 if any(i.status == "FAIL" for i in items) else 0), table(items)
