"""The endpoint itself: its state, the plumbing (connection, tlog, signing)
and the loop `poll(now)` that drains the socket and dispatches each message."""
from __future__ import annotations

import math
import struct
import time

import numpy as np

from companion.link import signing
from companion.link.mavlink import ML, PLANE_MODE_NAMES, connect, read_messages
from sitl.mavlink.adsb import AdsbReceiver, icao_for
from sitl.mavlink.endpoint.commands import Commands
from sitl.mavlink.endpoint.config import (
    ACCEPTED,
    DEFAULT_INTERVALS,
    DENIED,
    FAILED,
    MAX_MESSAGES_PER_POLL,
    MAX_SIGNING_STREAMS,
    MODES_FLOWN,
    UNSUPPORTED,
    EndpointConfig,
    Stats,
    Upload,
    log,
)
from sitl.mavlink.endpoint.mission import Mission
from sitl.mavlink.endpoint.parameters import Parameters, endpoint_parameters
from sitl.mavlink.endpoint.streams import Streams
from sitl.vehicle.jsbsim_vehicle import JSBSimVehicle


class VehicleEndpoint(Commands, Parameters, Mission, Streams):
    """ArduPlane-like MAVLink for one JSBSimVehicle of a world."""

    def __init__(self, vehicle: JSBSimVehicle, world, url: str, sysid: int = 1,
                 config: EndpointConfig = EndpointConfig(), seed: int = 0,
                 epoch_unix_s: float | None = None, icao: int | None = None):
        self.vehicle = vehicle
        self.world = world
        self.url = url
        self.sysid = sysid
        self.config = config
        self.conn = connect(url, sysid, ML.MAV_COMP_ID_AUTOPILOT1)
        self.mav = self.conn.mav
        if config.signing_key is not None:
            signing.sign(self.conn, signing.load_key(config.signing_key), signing.now_timestamp())
        self.epoch = time.time() if epoch_unix_s is None else epoch_unix_s
        self.stats = Stats()
        self.intervals = dict(DEFAULT_INTERVALS)
        self._next_send: dict[int, float] = {}
        self._next_heartbeat_sim = 0.0
        self._next_heartbeat_wall = 0.0
        self._adsb = AdsbReceiver(config.adsb, np.random.default_rng([seed, 246]))
        self._adsb_seen: set[str] = set()
        self._adsb_pass: list[str] = []                 # targets still to send in this pass
        self._adsb_pass_started = -math.inf
        self._adsb_next_message = 0.0
        self._upload: Upload | None = None
        self._signing_streams: set[tuple[int, int, int]] = set()
        self._started = world.time if world is not None else 0.0     # the estimator's start
        self._companion: tuple | None = None           # (sys, comp) that commands us
        self._companion_heard = (-math.inf, -math.inf)     # (sim, wall) of its last HEARTBEAT: the watchdog
        self._guided_since: tuple[float, float] | None = None
        self._watchdog_tripped_in_guided = False
        self._frozen = None                            # the sample a lost GPS keeps sending
        self.companion_heartbeats = 0                  # for the lockstep barrier
        self.lockstep = False                          # SYSTEM_TIME comes from the barrier only
        self._last_bad_log = -math.inf
        self.now = 0.0
        home_alt = vehicle.airport.field_elevation
        self.params = endpoint_parameters(vehicle, sysid, icao or icao_for(vehicle.id), config)
        self._home = (vehicle.airport.frame.lat0_deg, vehicle.airport.frame.lon0_deg, home_alt)
        if vehicle.autopilot is not None:
            vehicle.autopilot.mis_restart = config.mis_restart
        self._tlog = open(config.tlog, "wb") if config.tlog else None
        self.mav.send_callback = self._sent
        self.mav.send_callback_args, self.mav.send_callback_kwargs = (), {}

    # -- plumbing -------------------------------------------------------------------
    def _stamp(self) -> bytes:
        return struct.pack(">Q", int((self.epoch + self.now) * 1e6))

    def _sent(self, msg) -> None:
        self.stats.sent += 1
        if self._tlog is not None:
            self._tlog.write(self._stamp() + msg.get_msgbuf())

    def signing_counts(self) -> dict | None:
        return signing.counts(self.conn) if self.config.signing_key is not None else None

    def close(self) -> None:
        if self._tlog is not None:
            self._tlog.close()
            self._tlog = None
        try:
            self.conn.close()
        except OSError:
            pass

    @property
    def boot_ms(self) -> int:
        return int(self.now * 1000) & 0xFFFFFFFF

    def _result(self, result: int) -> int:
        name = {ACCEPTED: "ACCEPTED", DENIED: "DENIED", FAILED: "FAILED",
                UNSUPPORTED: "UNSUPPORTED"}.get(result, str(result))
        self.stats.results[name] = self.stats.results.get(name, 0) + 1
        return result

    # -- the loop -------------------------------------------------------------------
    def poll(self, now: float) -> None:
        self.now = now
        try:
            messages = read_messages(self.conn, MAX_MESSAGES_PER_POLL)
        except (OSError, ValueError, struct.error, IndexError, TypeError) as exc:
            self._bad(f"receive failed: {exc}")
            messages = []
        for msg in messages:
            self._receive(msg)
        self._watchdog()
        self._resend_mission_request()
        self._send_streams()

    def restart_streams(self) -> None:
        """Send every stream (and a heartbeat) at the next poll, as if just booted."""
        self._next_send.clear()
        self._next_heartbeat_sim = self.now

    def sync_time(self) -> None:
        """Lockstep barrier: tell the companion the sim second it must answer."""
        self._send_once(ML.MAVLINK_MSG_ID_SYSTEM_TIME)
        interval = self.intervals.get(ML.MAVLINK_MSG_ID_SYSTEM_TIME)
        if interval:
            self._next_send[ML.MAVLINK_MSG_ID_SYSTEM_TIME] = self.now + interval

    def _bad(self, why: str) -> None:
        self.stats.bad_frames += 1
        wall = time.monotonic()
        if wall - self._last_bad_log > 5.0:            # log, but never flood the log
            log.warning("%s: malformed MAVLink (%d so far): %s", self.vehicle.id,
                        self.stats.bad_frames, why)
            self._last_bad_log = wall

    def _stream_ok(self, msg, peer) -> bool:
        """ArduPilot's table of signing streams: MAVLINK_MAX_SIGNING_STREAMS (16)
        (link id, system, component), shared by every channel, never pruned;
        a 17th is refused (MAVLINK_SIGNING_STATUS_TOO_MANY_STREAMS)."""
        stream = (msg._link_id, *peer)
        if stream in self._signing_streams:
            return True
        if len(self._signing_streams) >= MAX_SIGNING_STREAMS:
            self.stats.results["too_many_signing_streams"] = self.stats.results.get("too_many_signing_streams", 0) + 1
            return False
        self._signing_streams.add(stream)
        return True

    def _receive(self, msg) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self._bad(getattr(msg, "reason", "bad data"))
            return
        if kind.startswith("UNKNOWN_"):
            self.stats.unknown_messages += 1
            return
        self.stats.received += 1
        if self._tlog is not None:
            self._tlog.write(self._stamp() + msg.get_msgbuf())
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        if peer[0] == self.sysid and peer[1] == ML.MAV_COMP_ID_AUTOPILOT1:
            return                                     # our own echo
        if self.config.signing_key is not None and getattr(msg, "_signed", False) and not self._stream_ok(msg, peer):
            return
        handler = getattr(self, "_on_" + kind, None)
        if handler is None:
            return
        if hasattr(msg, "target_system") and msg.target_system not in (0, self.sysid):
            return
        if hasattr(msg, "target_component") and msg.target_component not in (0, ML.MAV_COMP_ID_AUTOPILOT1):
            return
        try:
            handler(msg, peer)
        except (ValueError, TypeError, OverflowError, struct.error) as exc:
            self._bad(f"{kind} could not be handled: {exc}")

    def _watchdog(self) -> None:
        """What params/ardupilot/companion_watchdog.lua does on ArduPlane,
        with its CWD_ parameters: armed in GUIDED, CWD_TIMEOUT s without a
        HEARTBEAT from the companion (CWD_SYSID, 0 = ours; CWD_COMPID) since
        the later of its last one and the entry into GUIDED switch to the
        CWD_ACTION mode; never before the companion was first heard (GUIDED is
        then a ground station's). On the sim clock like the script (the firmware's
        millis), and here also on the wall clock: an accelerated SITL that is
        not in lockstep must not trip on a companion's ordinary latency."""
        p = self.params
        ap = self.vehicle.autopilot
        if ap.mode != "GUIDED" or not ap.armed:
            self._guided_since = None
            self._watchdog_tripped_in_guided = False
            return
        if self._guided_since is None:
            self._guided_since = (self.now, time.monotonic())
        if not p["CWD_ENABLE"].value or self._watchdog_tripped_in_guided or self._companion_heard[0] == -math.inf:
            return
        sim0, wall0 = self._guided_since
        heard_sim, heard_wall = self._companion_heard
        since_sim, since_wall = max(sim0, heard_sim), max(wall0, heard_wall)
        limit = float(p["CWD_TIMEOUT"].value)
        if self.now - since_sim > limit and time.monotonic() - since_wall > limit:
            action = PLANE_MODE_NAMES.get(int(p["CWD_ACTION"].value), "LOITER")
            log.warning("%s: companion silent for %.1f s in GUIDED: %s", self.vehicle.id, self.now - since_sim,
                        action)
            if ap.set_mode(action if action in MODES_FLOWN else "LOITER", self.vehicle.sample):
                self.stats.watchdog_trips += 1
                self._watchdog_tripped_in_guided = True
                self._send_status(ML.MAV_SEVERITY_CRITICAL,
                                  f"CWD: companion lost {self.now - since_sim:.1f} s in GUIDED: mode "
                                  f"{int(p['CWD_ACTION'].value)}")
