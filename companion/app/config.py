"""params/companion.toml, parsed into typed, validated settings. An error
names the file and the key."""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from .. import units
from ..aircraft import DEFAULT_RESPONSE, Performance
from ..autonomy.approach import GoAroundRules
from .loop import LoopConfig
from ..config import ConfigError, Section, load_toml, params_path, resolve
from ..link.traffic import TrafficConfig
from ..airspace.airport import load_airport
from ..link.mavlink import PLANE_MODES
from ..sorts import PLANNERS

DEFAULT_COMPANION = params_path("companion.toml")


@dataclass(frozen=True)
class CompanionConfig:
    source: str
    system_id: int
    target_system: int
    ack_timeout_s: float
    command_retries: int
    signing_key: Path | None    # MAVLink 2 signing key file (companion.link.signing), None: unsigned
    altitude_lead_s: float      # the moving altitude target's lead (companion.link.altitude)
    loop: LoopConfig
    planner: str
    planner_params: Path
    costmap: Path | None
    deadline_s: float
    traffic: TrafficConfig
    airport: Path
    pattern_rules: Path
    aircraft: Path
    response: str                  # which of the aircraft file's responses the planner predicts with
    go_around: GoAroundRules
    log_dir: Path
    status_interval_s: float

    def at_airport(self, airport: str | Path) -> "CompanionConfig":
        """The same settings at another airport file (refused if the
        settings name a runway it has not)."""
        ap = load_airport(airport)
        if self.loop.runway is not None and self.loop.runway not in [r.ident for r in ap.runways]:
            raise ConfigError(f"--airport {airport}: the settings' [airport] runway {self.loop.runway!r} is not "
                              f"one of {ap.icao}'s {[r.ident for r in ap.runways]}; set runway = \"auto\"")
        return replace(self, airport=Path(airport))

    @staticmethod
    def load(path: str | Path = DEFAULT_COMPANION) -> "CompanionConfig":
        path = Path(path)
        cfg = load_toml(path)
        li = cfg.section("link")
        system_id = li.integer("system_id", 0, min=0, max=255)
        target_system = li.integer("target_system", 0, min=0, max=255)
        hb = li.number("heartbeat_timeout_s", 3.0, min=0.5, max=60)
        reconnect = li.number("reconnect_after_s", 5.0, min=0.5, max=600)
        ack = li.number("ack_timeout_s", 1.0, min=0.05, max=30)
        retries = li.integer("command_retries", 2, min=0, max=20)
        key_text = li.string("signing_key", "")
        signing_key = resolve(path, key_text) if key_text else None
        altitude_lead = li.number("altitude_lead_s", 6.0, min=0, max=60)
        li.done()

        en = cfg.section("engagement")
        engage = en.string("engage", "on_guided", choices=("on_guided", "at_start"))
        after = en.string("after_link_loss", "resume", choices=("resume", "standby"))
        after_restart = en.string("after_restart", "resume", choices=("resume", "standby"))
        restart_window = en.number("restart_window_s", 600, min=10, max=86400)
        watchdog_grace = en.number("watchdog_grace_s", 10, min=0, max=120)
        resume_from = tuple(en.strings("resume_from_modes", ["LOITER"], choices=tuple(PLANE_MODES)))
        refusals = en.integer("refusals_to_standby", 3, min=1, max=100)
        mode_timeout = en.number("mode_change_timeout_s", 5.0, min=0.5, max=120)
        stale = en.number("ownship_stale_s", 2.0, min=0.2, max=30)
        wind_wait = en.number("wind_wait_s", 3.0, min=0, max=120)
        en.done()

        pl = cfg.section("planning")
        planner = pl.string("planner", "sorts", choices=tuple(PLANNERS))
        planner_params = _existing(pl, "params", path, "sorts.toml")
        cm = pl.string("costmap", "")
        costmap = _existing(pl, "costmap", path, cm) if cm else None
        deadline = pl.number("deadline_s", 2.0, min=0.05, max=19)
        pl.done()

        tr = cfg.section("traffic")
        own_icao = tr.icao("own_icao")
        traffic = TrafficConfig(
            nearest=tr.integer("nearest", 4, min=1, max=50),
            vertical_weight=tr.number("vertical_weight", 5.0, min=0, max=100),
            stale_s=tr.number("stale_s", 5.0, min=0.5, max=60),
            drop_after_s=tr.number("drop_after_s", 10.0, min=1.0, max=120),
            max_range_m=tr.number("max_range_m", 15000, min=500, max=200000),
            max_tracks=tr.integer("max_tracks", 100, min=1, max=10000),
            max_speed_mps=units.kt_to_mps(tr.number("max_speed_kt", 290, min=50, max=2000)),
            max_climb_mps=units.fpm_to_mps(tr.number("max_climb_fpm", 8000, min=500, max=50000)),
            jump_margin_m=tr.number("jump_margin_m", 300, min=10, max=10000),
            own_icao=own_icao)
        tr.done()

        ap = cfg.section("airport")
        airport = _existing(ap, "file", path, "airports/kbtp.toml")
        rules = _existing(ap, "pattern_rules", path, "pattern.toml")
        runway = ap.string("runway", "auto")
        if runway != "auto":           # checked now, not when the pilot first selects GUIDED
            try:
                load_airport(airport).runway(runway)
            except KeyError as exc:
                raise ap.error("runway", exc.args[0]) from None
        ap.done()
        ac = cfg.section("aircraft")
        aircraft = _existing(ac, "file", path, "aircraft/c172p.toml")
        response = ac.string("response", DEFAULT_RESPONSE)
        try:                           # the file has it: checked now, not at the first decision
            Performance.load(aircraft, response)
        except ConfigError as exc:
            raise ac.error("response", str(exc)) from None
        ac.done()

        la = cfg.section("landing")
        go_around = GoAroundRules(
            horizontal=la.number("go_around_horizontal_m", 300, min=0, max=5000),
            vertical=units.ft_to_m(la.number("go_around_vertical_ft", 300, min=0, max=5000)),
            horizon_s=la.number("go_around_horizon_s", 30, min=0, max=300),
            occupied_eta_s=la.number("runway_occupied_eta_s", 20, min=0, max=300),
            lowest=units.ft_to_m(la.number("committed_below_ft", 50, min=0, max=1000)))
        la.done()

        lg = cfg.section("log")
        log_dir = Path(lg.string("dir", "runs/companion"))
        status = lg.number("status_interval_s", 10, min=1, max=3600)
        statustext = lg.number("statustext_interval_s", 5, min=0, max=3600)
        lg.done()
        cfg.done()

        loop = LoopConfig(engage=engage, after_link_loss=after, after_restart=after_restart,
                          restart_window_s=restart_window, watchdog_grace_s=watchdog_grace,
                          resume_from=resume_from,
                          runway=None if runway == "auto" else runway,
                          heartbeat_timeout_s=hb, reconnect_after_s=reconnect, ownship_stale_s=stale,
                          wind_wait_s=wind_wait, refusals_to_standby=refusals,
                          mode_change_timeout_s=mode_timeout, statustext_interval_s=statustext,
                          status_interval_s=status)
        return CompanionConfig(str(path), system_id, target_system, ack, retries, signing_key, altitude_lead,
                               loop, planner,
                               planner_params, costmap, deadline, traffic, airport, rules, aircraft, response,
                               go_around, log_dir, status)


def _existing(sec: Section, key: str, base: Path, value: str | None = None) -> Path:
    text = sec.string(key, value)
    p = resolve(base, text)
    if not p.is_file():
        raise ConfigError(f"{sec.file}: key '{sec.key_name(key)}': file not found: {text}")
    return p
