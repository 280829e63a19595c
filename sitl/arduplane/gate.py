"""The companion's link to the firmware, through the sim clock (lockstep).

Byte for byte, every datagram between the firmware's SERIAL0 (sent to us as
`udpclient`) and the companion's URL is passed on unchanged. Only the
message ids are looked at, for the same barrier as the SITL's own endpoints
(sitl.mavlink.lockstep): when the firmware's SYSTEM_TIME has gone to the
companion, the physics waits for the companion's next HEARTBEAT (its
commands for that second come before it), so the firmware handles them at
the same sim time whatever the load on the machine. A companion silent for
`timeout_s` of wall time is let go and the firmware runs on free (as an
aircraft flies on through a link outage); heard again, it is waited for again.
"""
from __future__ import annotations

import logging
import select
import socket
import time

log = logging.getLogger(__name__)
SYSTEM_TIME, HEARTBEAT = 2, 0
AUTOPILOT_COMPONENT = 1


def message_ids(data: bytes):
    """(msgid, sysid, compid) of each MAVLink 1 or 2 frame in a datagram
    (framing only: the bytes themselves are passed on untouched)."""
    i, n = 0, len(data)
    while i + 8 <= n:
        stx = data[i]
        if stx == 0xFD and i + 12 <= n:
            length, incompat = data[i + 1], data[i + 2]
            yield data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16, data[i + 5], data[i + 6]
            i += 12 + length + (13 if incompat & 1 else 0)
        elif stx == 0xFE:
            yield data[i + 5], data[i + 3], data[i + 4]
            i += 8 + data[i + 1]
        else:
            i += 1


def _udp_target(url: str) -> tuple[str, tuple[str, int]]:
    kind, host, port = url.split(":")
    return kind, (host, int(port))


class ClockGate:
    """`url` is the companion's side: udpout:HOST:PORT (we send there; it
    answers to us) or udpin:HOST:PORT (we listen there)."""

    def __init__(self, url: str, lockstep: bool, timeout_s: float = 10.0, connect_timeout_s: float = 30.0):
        kind, addr = _udp_target(url)
        self.firmware_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.firmware_side.bind(("127.0.0.1", 0))
        self.companion_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if kind == "udpin":
            self.companion_side.bind(addr)
            self.companion = None
        else:
            self.companion_side.bind(("0.0.0.0" if addr[0] not in ("127.0.0.1", "localhost") else "127.0.0.1", 0))
            self.companion = addr
        for s in (self.firmware_side, self.companion_side):
            s.setblocking(False)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.firmware = None
        self.lockstep = lockstep
        self.timeout_s = timeout_s
        self.connect_timeout_s = connect_timeout_s
        self.heartbeats = 0               # the companion's, passed on
        self.system_times = 0             # the firmware's, passed on
        self._due = False                 # a SYSTEM_TIME went out: the next heartbeat closes the second
        self.free = True                  # running free (no companion yet, or let go)
        self.released = 0
        self.rejoined = 0
        self.datagrams = {"to_companion": 0, "to_firmware": 0}

    @property
    def firmware_port(self) -> int:
        """Where the firmware sends its SERIAL0 (--serial0 udpclient:127.0.0.1:PORT)."""
        return self.firmware_side.getsockname()[1]

    def poll(self) -> None:
        """Pass on everything waiting, both ways."""
        ready, _, _ = select.select([self.firmware_side, self.companion_side], [], [], 0)
        if self.firmware_side in ready:
            self._pump_from_firmware()
        if self.companion_side in ready:
            self._pump_from_companion()

    def _pump_from_firmware(self) -> None:
        while True:
            try:
                data, peer = self.firmware_side.recvfrom(65536)
            except BlockingIOError:
                return
            self.firmware = peer
            if self.companion is not None:
                self.companion_side.sendto(data, self.companion)
                self.datagrams["to_companion"] += 1
            for msgid, _, compid in message_ids(data):
                if msgid == SYSTEM_TIME and compid == AUTOPILOT_COMPONENT:
                    self.system_times += 1
                    self._due = True

    def _pump_from_companion(self) -> None:
        while True:
            try:
                data, peer = self.companion_side.recvfrom(65536)
            except BlockingIOError:
                return
            if self.companion is None or self.companion != peer:
                self.companion = peer            # udpin: answer whoever spoke last
            if self.firmware is not None:
                self.firmware_side.sendto(data, self.firmware)
                self.datagrams["to_firmware"] += 1
            for msgid, _, compid in message_ids(data):
                if msgid == HEARTBEAT and compid != AUTOPILOT_COMPONENT:
                    self.heartbeats += 1
                    self._due = False
                    if self.free and self.lockstep:
                        if self.heartbeats > 1:
                            self.rejoined += 1
                            log.info("lockstep: the companion heard again; waiting for it again")
                        self.free = False

    def must_wait(self) -> bool:
        return self.lockstep and not self.free and self._due

    def hold(self, stopped=lambda: False) -> bool:
        """Before the firmware's next step: wait, passing datagrams on, until
        the companion has closed the second (True if it waited)."""
        if not self.must_wait():
            return False
        deadline = time.monotonic() + self.timeout_s
        while self._due and not stopped():
            if time.monotonic() > deadline:
                self.free = True
                self.released += 1
                log.info("lockstep: the companion silent for %.0f s; running the firmware free", self.timeout_s)
                break
            select.select([self.firmware_side, self.companion_side], [], [], 0.001)
            self.poll()
        return True

    def close(self) -> None:
        self.firmware_side.close()
        self.companion_side.close()
