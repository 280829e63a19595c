"""A UDP relay between a SITL vehicle endpoint and a companion, to test a bad link.

Topology (all on one host, loopback by default)::

    SITL  udpout:127.0.0.1:L  ──►  [vehicle socket, bound to L]
                                         │  relay thread
                                   [companion socket, ephemeral] ──►  127.0.0.1:F
                                                                       companion udpin:127.0.0.1:F

The vehicle side sends to the relay's *listen port* L; the relay remembers the
address it last heard the vehicle side from. Every datagram from the vehicle
side is forwarded, from the relay's second (companion) socket, to the *forward
port* F where the companion listens. The companion answers to whoever sent to
it, i.e. to that second socket, and those datagrams are forwarded to the
remembered vehicle address. One datagram in is one datagram out: MAVLink
frames never span UDP datagrams, and the relay keeps it that way.

What it does to the link:

- ``cut(seconds)`` / ``restore()``: an outage, both directions, for a number
  of wall-clock seconds or until restored. Datagrams arriving during an outage
  are read from the sockets and discarded (they do not pile up in the kernel
  buffers and burst out when the link comes back), and counted.
- ``inject_to_vehicle(data)`` / ``inject_to_companion(data)``: raw bytes sent
  as if they came from the other side (a ground station's command, fuzzing).

- ``impair(Impairment(...))``: loss, delay with jitter, duplication and
  reordering, both directions, drawn from a seeded generator. An impaired
  datagram waits on a heap that the relay loop drains, the time of the next
  one due bounding its ``select()``.

Every outgoing datagram, relayed or injected, goes through one chokepoint,
:meth:`UdpRelay._route`, which decides its fate (dropped by an outage or by
loss; how many copies; when each is due) and then transmits it, now or from
the heap, with :meth:`UdpRelay._transmit`.

Standard library only, so it can sit between any two UDP programs (it knows
nothing about MAVLink). Socket errors never end the relay thread: they are
logged at debug level on ``logging.getLogger(__name__)`` and counted in
``stats.errors``.

Example::

    with UdpRelay(listen_port=14550, forward_port=14560) as relay:
        # sitl run --endpoint udpout:127.0.0.1:14550
        # companion run --link udpin:127.0.0.1:14560
        relay.cut(5.0)          # a five-second outage
        print(relay.stats)
"""
from __future__ import annotations

import enum
import heapq
import itertools
import logging
import math
import random
import select
import socket
import threading
import time
from dataclasses import dataclass, replace

from ..errors import SitlError

log = logging.getLogger(__name__)

MAX_DATAGRAM = 65535            # bytes; the largest UDP payload, so nothing is ever truncated
SELECT_TIMEOUT_S = 0.05         # how long the loop waits for traffic: bounds stop()'s latency
DRAIN_PER_WAKEUP = 256          # datagrams read from one socket per select(), for fairness
RECEIVE_BUFFER = 4 << 20        # room for bursts while the sim or the companion is busy


MAX_DELAY_S = 60.0      # the longest delay, jitter or reordering hold a link may be given


class RelayError(SitlError, ValueError):
    """An impairment or a port the relay cannot work with."""


@dataclass(frozen=True)
class Impairment:
    """What the link does to each datagram, in either direction: lost with
    probability `loss`; else delayed by `delay_s` plus a uniform 0..`jitter_s`;
    sent twice with probability `duplicate`; held back another `reorder_s`
    with probability `reorder`, so that later ones overtake it."""
    loss: float = 0.0
    delay_s: float = 0.0
    jitter_s: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    reorder_s: float = 0.05
    seed: int = 0

    def __post_init__(self):
        for name in ("loss", "duplicate", "reorder"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0.0 <= v <= 1.0):
                raise RelayError(f"{name} must be a probability 0..1, not {v!r}")
        for name in ("delay_s", "jitter_s", "reorder_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0.0 <= v <= MAX_DELAY_S):
                raise RelayError(f"{name} must be 0..{MAX_DELAY_S:g} s, not {v!r}")

    @property
    def active(self) -> bool:
        return bool(self.loss or self.delay_s or self.jitter_s or self.duplicate or self.reorder)


class Direction(enum.Enum):
    """Which way a datagram travels."""
    TO_COMPANION = "to_companion"
    TO_VEHICLE = "to_vehicle"


@dataclass
class RelayStats:
    """What the relay has done so far. `UdpRelay.stats` returns a consistent copy.

    `forwarded_*` and `bytes_*` count relayed datagrams that were delivered;
    injected datagrams are counted in `injected_*` only. `dropped_*` counts every
    datagram an outage discarded, relayed or injected. `unroutable_to_vehicle`
    counts datagrams for the vehicle side dropped because the vehicle had not
    sent anything yet (its address is unknown). `errors` counts socket errors
    (receive or send) that the relay logged and carried on from.
    """
    forwarded_to_companion: int = 0
    forwarded_to_vehicle: int = 0
    bytes_to_companion: int = 0
    bytes_to_vehicle: int = 0
    dropped_to_companion: int = 0
    dropped_to_vehicle: int = 0
    injected_to_companion: int = 0
    injected_to_vehicle: int = 0
    unroutable_to_vehicle: int = 0
    errors: int = 0
    lost_to_companion: int = 0          # dropped by the impairment's loss
    lost_to_vehicle: int = 0
    duplicated_to_companion: int = 0    # extra copies sent
    duplicated_to_vehicle: int = 0
    delayed: int = 0                    # datagrams that waited on the heap


class UdpRelay:
    """A UDP relay between a vehicle endpoint and a companion, in a daemon thread.

    `listen_port` is where the vehicle side sends (its endpoint is
    ``udpout:<host>:<listen_port>``); 0 picks a free port, readable from
    `listen_port` after `start()`. `forward_port` is where the companion
    listens (``udpin:<host>:<forward_port>``). The relay is started once:
    `start()`, then `stop()` (or use it as a context manager).
    """

    def __init__(self, listen_port: int, forward_port: int, host: str = "127.0.0.1"):
        for name, port in (("listen_port", listen_port), ("forward_port", forward_port)):
            if not isinstance(port, int) or not 0 <= port <= 65535:
                raise RelayError(f"{name} must be a port number 0..65535, not {port!r}")
        if forward_port == 0:
            raise RelayError("forward_port must be the companion's port, not 0")
        self.host = host
        self.listen_port = listen_port
        self.forward_port = forward_port
        self._companion_addr = (host, forward_port)
        self._vehicle_addr: tuple | None = None     # last address the vehicle side sent from
        self._vehicle_sock: socket.socket | None = None
        self._companion_sock: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._stopping = threading.Event()
        self._lock = threading.Lock()                # guards _stats, _outage_until and sends
        self._stats = RelayStats()
        self._outage_until = 0.0                     # time.monotonic() the outage ends; inf: until restore()
        self._stopped = False
        self._impairment = Impairment()
        self._rng = random.Random(0)
        self._heap: list = []                        # (due, seq, direction, data, injected)
        self._seq = itertools.count()

    # -- lifecycle -----------------------------------------------------------

    def start(self) -> UdpRelay:
        """Bind both sockets and start the relay thread. Bind errors (a port in
        use) raise OSError here, not in the thread. Returns self."""
        if self._thread is not None or self._stopped:
            raise RuntimeError("a UdpRelay is started once (make a new one after stop())")
        vehicle = companion = None
        try:
            vehicle = self._open_socket(self.listen_port)
            companion = self._open_socket(0)
            if companion.getsockname()[1] == self.forward_port:
                # the OS may hand out the very port the companion is about to bind (a test's
                # just-released free port): take another, so the companion can bind it
                other = self._open_socket(0)
                companion.close()
                companion = other
        except OSError:
            for s in (vehicle, companion):
                if s is not None:
                    s.close()
            raise
        self._vehicle_sock, self._companion_sock = vehicle, companion
        self.listen_port = vehicle.getsockname()[1]
        self._thread = threading.Thread(target=self._run, name=f"udp-relay-{self.listen_port}",
                                        daemon=True)
        self._thread.start()
        log.debug("relay %s:%d -> %s:%d started (companion-side socket %s)", self.host, self.listen_port,
                  self.host, self.forward_port, companion.getsockname())
        return self

    def stop(self) -> None:
        """Stop the thread (within about SELECT_TIMEOUT_S), join it and close
        both sockets, so the ports can be bound again. Idempotent; safe to call
        on a relay that was never started."""
        self._stopped = True
        self._stopping.set()
        thread, self._thread = self._thread, None
        if thread is not None and thread is not threading.current_thread():
            thread.join()
        for attr in ("_vehicle_sock", "_companion_sock"):
            sock = getattr(self, attr)
            setattr(self, attr, None)
            if sock is not None:
                with self._lock:           # not in the middle of an injected send
                    sock.close()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def __enter__(self) -> UdpRelay:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # -- the link's condition --------------------------------------------------

    def cut(self, seconds: float | None = None) -> None:
        """Start an outage: drop everything, both ways, for `seconds` of wall
        time from now, or until `restore()` when None. A new cut replaces the
        current one (it can shorten it)."""
        if seconds is not None and not (isinstance(seconds, (int, float)) and seconds >= 0):
            raise RelayError(f"cut() takes a number of seconds >= 0 or None, not {seconds!r}")
        until = math.inf if seconds is None else time.monotonic() + float(seconds)
        with self._lock:
            self._outage_until = until
        log.debug("relay %d: link cut for %s", self.listen_port,
                  "ever (until restore)" if seconds is None else f"{seconds} s")

    def impair(self, impairment: Impairment) -> None:
        """From now on, loss, delay, jitter, duplication and reordering as
        `impairment` says (Impairment() for a clean link)."""
        if not isinstance(impairment, Impairment):
            raise TypeError(f"impair() takes an Impairment, not {impairment!r}")
        with self._lock:
            self._impairment = impairment
            self._rng = random.Random(impairment.seed)
        log.debug("relay %d: %s", self.listen_port, impairment)

    def restore(self) -> None:
        """End an outage now (no effect if there is none)."""
        with self._lock:
            self._outage_until = 0.0
        log.debug("relay %d: link restored", self.listen_port)

    @property
    def in_outage(self) -> bool:
        """Whether the link is cut at this instant."""
        return self._outage_at(time.monotonic())

    @property
    def vehicle_address(self) -> tuple | None:
        """The address the vehicle side last sent from (None until it has sent)."""
        return self._vehicle_addr

    @property
    def stats(self) -> RelayStats:
        """A consistent copy of the counters."""
        with self._lock:
            return replace(self._stats)

    # -- injection -------------------------------------------------------------

    def inject_to_vehicle(self, data: bytes, force: bool = False) -> bool:
        """Send `data`, as one datagram, to the vehicle side as if the companion
        had sent it. An outage drops it unless `force`. Returns whether it was
        sent: False if dropped, if the vehicle has not sent anything yet (its
        address is unknown), or on a socket error."""
        return self._inject(Direction.TO_VEHICLE, data, force)

    def inject_to_companion(self, data: bytes, force: bool = False) -> bool:
        """Send `data`, as one datagram, to the companion as if the vehicle had
        sent it. An outage drops it unless `force`. Returns whether it was sent."""
        return self._inject(Direction.TO_COMPANION, data, force)

    def _inject(self, direction: Direction, data: bytes, force: bool) -> bool:
        if not self.running:
            raise RuntimeError("the relay is not running: start() it first")
        return self._route(direction, bytes(data), injected=True, force=force)

    # -- internals -------------------------------------------------------------

    def _open_socket(self, port: int) -> socket.socket:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            try:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER)
            except OSError:
                pass
            sock.bind((self.host, port))
            sock.setblocking(False)
        except OSError:
            sock.close()
            raise
        return sock

    def _outage_at(self, now: float) -> bool:
        with self._lock:
            return now < self._outage_until

    def _count(self, **increments: int) -> None:
        with self._lock:
            for name, n in increments.items():
                setattr(self._stats, name, getattr(self._stats, name) + n)

    def _run(self) -> None:
        vehicle, companion = self._vehicle_sock, self._companion_sock
        assert vehicle is not None and companion is not None
        sockets = [vehicle, companion]
        while not self._stopping.is_set():
            self._send_due(time.monotonic())
            with self._lock:
                wait = SELECT_TIMEOUT_S if not self._heap else min(
                    SELECT_TIMEOUT_S, max(self._heap[0][0] - time.monotonic(), 0.0))
            try:
                readable, _, _ = select.select(sockets, [], [], wait)
            except (OSError, ValueError) as exc:       # a socket closed under us: we are stopping
                log.debug("relay %d: select failed (%s)", self.listen_port, exc)
                if self._stopping.wait(SELECT_TIMEOUT_S):
                    break
                continue
            for sock in readable:
                direction = Direction.TO_COMPANION if sock is vehicle else Direction.TO_VEHICLE
                self._drain(sock, direction)

    def _drain(self, sock: socket.socket, direction: Direction) -> None:
        """Read what is waiting on one socket (at most DRAIN_PER_WAKEUP) and route it."""
        for _ in range(DRAIN_PER_WAKEUP):
            try:
                data, addr = sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:     # e.g. ECONNREFUSED from an earlier send's ICMP error
                log.debug("relay %d: receive %s failed (%s)", self.listen_port, direction.value, exc)
                self._count(errors=1)
                return
            if direction is Direction.TO_COMPANION:
                if addr != self._vehicle_addr:
                    log.debug("relay %d: vehicle side is at %s", self.listen_port, addr)
                    self._vehicle_addr = addr
            self._route(direction, data, injected=False, force=False)

    def _route(self, direction: Direction, data: bytes, *, injected: bool, force: bool) -> bool:
        """Decide the fate of one outgoing datagram and transmit it. The one
        place link impairments apply (see the module's docstring). Called from
        the relay thread for relayed datagrams and from the caller's thread for
        injected ones. Returns whether the datagram was sent."""
        now = time.monotonic()
        if not force and self._outage_at(now):
            self._count(**{f"dropped_{direction.value}": 1})
            return False
        with self._lock:
            imp, rng = self._impairment, self._rng
            if not imp.active or force:
                due = [now]
            elif rng.random() < imp.loss:
                due = []
                setattr(self._stats, f"lost_{direction.value}", getattr(self._stats, f"lost_{direction.value}") + 1)
            else:
                due = [now + imp.delay_s + imp.jitter_s * rng.random()
                       + (imp.reorder_s if rng.random() < imp.reorder else 0.0)]
                if rng.random() < imp.duplicate:
                    due.append(due[0] + imp.jitter_s * rng.random())
                    name = f"duplicated_{direction.value}"
                    setattr(self._stats, name, getattr(self._stats, name) + 1)
            later = [t for t in due if t > now]
            for t in later:
                heapq.heappush(self._heap, (t, next(self._seq), direction, data, injected))
            self._stats.delayed += len(later)
        sent = False
        for t in due:
            if t <= now:
                sent = self._transmit(direction, data, injected=injected) or sent
        return sent or bool(later)

    def _send_due(self, now: float) -> None:
        """Transmit the waiting datagrams that are due (an outage meanwhile drops them)."""
        while True:
            with self._lock:
                if not self._heap or self._heap[0][0] > now:
                    return
                _, _, direction, data, injected = heapq.heappop(self._heap)
                cut = now < self._outage_until
                if cut:
                    name = f"dropped_{direction.value}"
                    setattr(self._stats, name, getattr(self._stats, name) + 1)
            if not cut:
                self._transmit(direction, data, injected=injected)

    def _transmit(self, direction: Direction, data: bytes, *, injected: bool) -> bool:
        """Send one datagram now, from the companion-side socket to the companion
        or from the listen socket to the vehicle side, and count it."""
        if direction is Direction.TO_COMPANION:
            sock, addr = self._companion_sock, self._companion_addr
        else:
            sock, addr = self._vehicle_sock, self._vehicle_addr
            if addr is None:
                self._count(unroutable_to_vehicle=1)
                return False
        # The send and its count happen under the lock, so whoever has received
        # a datagram and then reads `stats` sees it counted.
        with self._lock:
            if sock is None or sock.fileno() < 0:       # stopped meanwhile
                return False
            try:
                sock.sendto(data, addr)
            except OSError as exc:   # buffer full, ICMP port unreachable, socket closed by stop()
                log.debug("relay %d: send %s (%d bytes) failed (%s)", self.listen_port, direction.value,
                          len(data), exc)
                self._stats.errors += 1
                return False
            st, way = self._stats, direction.value
            if injected:
                setattr(st, f"injected_{way}", getattr(st, f"injected_{way}") + 1)
            else:
                setattr(st, f"forwarded_{way}", getattr(st, f"forwarded_{way}") + 1)
                setattr(st, f"bytes_{way}", getattr(st, f"bytes_{way}") + len(data))
            return True
