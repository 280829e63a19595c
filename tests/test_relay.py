"""sitl/mavlink/relay.py: the UDP relay for bad-link experiments, with plain loopback
sockets (no SITL) and one real pymavlink HEARTBEAT each way."""
from __future__ import annotations

import socket
import time

import pytest

from companion.link.mavlink import ML, PLANE_MODES, connect, free_udp_port
from sitl.mavlink.relay import Impairment, RelayStats, UdpRelay

HOST = "127.0.0.1"
DEADLINE_S = 5.0        # generous: only a broken relay ever waits this long


def udp_socket(port: int = 0) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((HOST, port))
    s.settimeout(DEADLINE_S)
    return s


def wait_until(condition, what: str, deadline_s: float = DEADLINE_S):
    deadline = time.monotonic() + deadline_s
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.01)
    raise AssertionError(f"timed out waiting for {what}")


def receive_all(sock: socket.socket, n: int) -> list[bytes]:
    return [sock.recvfrom(65535)[0] for _ in range(n)]


def nothing_waiting(sock: socket.socket) -> bool:
    sock.setblocking(False)
    try:
        sock.recvfrom(65535)
    except BlockingIOError:
        return True
    finally:
        sock.settimeout(DEADLINE_S)
    return False


@pytest.fixture
def link():
    """A relay with a 'vehicle' socket (sending to the listen port) and a
    'companion' socket (listening on the forward port), the vehicle already
    heard from so both directions are routable."""
    companion = udp_socket()
    vehicle = udp_socket()
    relay = UdpRelay(free_udp_port(), companion.getsockname()[1]).start()
    to_relay = (HOST, relay.listen_port)
    vehicle.sendto(b"hello", to_relay)
    data, relay_addr = companion.recvfrom(65535)
    assert data == b"hello"
    assert relay.vehicle_address == vehicle.getsockname()
    yield relay, vehicle, companion, to_relay, relay_addr
    relay.stop()
    vehicle.close()
    companion.close()


def round_trip_flows(vehicle, companion, to_relay, relay_addr, tag: bytes) -> bool:
    """One datagram each way gets through (used to show the link is back)."""
    vehicle.sendto(b"v" + tag, to_relay)
    companion.sendto(b"c" + tag, relay_addr)
    return companion.recvfrom(65535)[0] == b"v" + tag and vehicle.recvfrom(65535)[0] == b"c" + tag


def test_datagrams_pass_both_ways_unchanged_and_in_order(link):
    relay, vehicle, companion, to_relay, relay_addr = link
    up = [bytes([i]) * (1 + 37 * i) for i in range(40)] + [b"", bytes(range(256)) * 200]
    down = [f"reply {i}".encode() * (i + 1) for i in range(40)]
    for d in up:
        vehicle.sendto(d, to_relay)
    assert receive_all(companion, len(up)) == up            # boundaries kept: one in, one out
    for d in down:
        companion.sendto(d, relay_addr)
    got, senders = zip(*(vehicle.recvfrom(65535) for _ in down), strict=True)
    assert list(got) == down
    assert set(senders) == {to_relay}                       # from the port the vehicle sends to
    s = relay.stats
    assert isinstance(s, RelayStats)
    assert s.forwarded_to_companion == 1 + len(up) and s.forwarded_to_vehicle == len(down)
    assert s.bytes_to_companion == len(b"hello") + sum(map(len, up))
    assert s.bytes_to_vehicle == sum(map(len, down))
    assert s.dropped_to_companion == s.dropped_to_vehicle == s.errors == 0


def test_timed_cut_drops_both_ways_then_traffic_flows_again(link):
    relay, vehicle, companion, to_relay, relay_addr = link
    before = relay.stats
    relay.cut(0.5)
    assert relay.in_outage
    vehicle.sendto(b"lost up", to_relay)
    companion.sendto(b"lost down", relay_addr)
    wait_until(lambda: relay.stats.dropped_to_companion == 1 and relay.stats.dropped_to_vehicle == 1,
               "both datagrams counted as dropped")
    assert nothing_waiting(companion) and nothing_waiting(vehicle)
    wait_until(lambda: not relay.in_outage, "the outage to end by itself")
    assert round_trip_flows(vehicle, companion, to_relay, relay_addr, b"after")
    s = relay.stats
    assert s.forwarded_to_companion == before.forwarded_to_companion + 1
    assert s.forwarded_to_vehicle == before.forwarded_to_vehicle + 1
    assert s.dropped_to_companion == 1 and s.dropped_to_vehicle == 1


def test_cut_until_restore(link):
    relay, vehicle, companion, to_relay, relay_addr = link
    relay.cut()
    for i in range(5):
        vehicle.sendto(b"up %d" % i, to_relay)
        companion.sendto(b"down %d" % i, relay_addr)
    wait_until(lambda: relay.stats.dropped_to_companion == 5 and relay.stats.dropped_to_vehicle == 5,
               "ten drops")
    assert relay.in_outage                                  # an untimed cut does not end by itself
    assert nothing_waiting(companion) and nothing_waiting(vehicle)
    relay.restore()
    assert not relay.in_outage
    assert round_trip_flows(vehicle, companion, to_relay, relay_addr, b"restored")


def test_inject_both_ways_and_force_through_an_outage(link):
    relay, vehicle, companion, to_relay, relay_addr = link
    assert relay.inject_to_vehicle(b"\xfd\x09 command from a GCS")
    data, sender = vehicle.recvfrom(65535)
    assert data == b"\xfd\x09 command from a GCS" and sender == to_relay
    assert relay.inject_to_companion(b"\x00fuzz\xff")
    data, sender = companion.recvfrom(65535)
    assert data == b"\x00fuzz\xff" and sender == relay_addr   # as if relayed from the vehicle

    relay.cut()
    assert not relay.inject_to_vehicle(b"dropped")
    assert not relay.inject_to_companion(b"dropped")
    assert relay.inject_to_vehicle(b"forced down", force=True)
    assert relay.inject_to_companion(b"forced up", force=True)
    assert vehicle.recvfrom(65535)[0] == b"forced down"     # the dropped ones never arrive
    assert companion.recvfrom(65535)[0] == b"forced up"
    relay.restore()
    s = relay.stats
    assert s.injected_to_vehicle == 2 and s.injected_to_companion == 2
    assert s.dropped_to_vehicle == 1 and s.dropped_to_companion == 1
    assert s.forwarded_to_vehicle == 0 and s.forwarded_to_companion == 1   # only the fixture's hello


def test_nothing_reaches_a_vehicle_that_has_not_spoken():
    with udp_socket() as companion, UdpRelay(free_udp_port(), companion.getsockname()[1]) as relay:
        assert relay.vehicle_address is None
        assert not relay.inject_to_vehicle(b"nobody to send to")
        wait_until(lambda: relay.stats.unroutable_to_vehicle == 1, "the unroutable datagram counted")
        assert relay.running


def test_stop_is_idempotent_and_frees_the_port():
    listen = free_udp_port()
    with udp_socket() as companion:
        relay = UdpRelay(listen, companion.getsockname()[1])
        with relay:
            assert relay.running and relay.listen_port == listen
        assert not relay.running
        relay.stop()
        relay.stop()
        with pytest.raises(RuntimeError):
            relay.inject_to_companion(b"after stop")
        with udp_socket(listen):                            # the listen port is free again
            pass
        again = UdpRelay(listen, companion.getsockname()[1]).start()   # and a new relay may take it
        try:
            with udp_socket() as vehicle:
                vehicle.sendto(b"again", (HOST, listen))
                assert companion.recvfrom(65535)[0] == b"again"
        finally:
            again.stop()
    UdpRelay(free_udp_port(), 9).stop()                     # stop() before start() is harmless


def test_relays_a_pymavlink_heartbeat_each_way():
    forward = free_udp_port()
    companion = connect(f"udpin:{HOST}:{forward}", 1, 191)
    with UdpRelay(free_udp_port(), forward) as relay:
        vehicle = connect(f"udpout:{HOST}:{relay.listen_port}", 1, 1)
        try:
            vehicle.mav.heartbeat_send(ML.MAV_TYPE_FIXED_WING, ML.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                       0, 15, ML.MAV_STATE_ACTIVE)
            hb = companion.recv_match(type="HEARTBEAT", blocking=True, timeout=5)
            assert hb is not None, "the vehicle's HEARTBEAT did not reach the companion"
            assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
            assert hb.type == ML.MAV_TYPE_FIXED_WING and hb.autopilot == ML.MAV_AUTOPILOT_ARDUPILOTMEGA
            assert hb.custom_mode == PLANE_MODES["GUIDED"] and hb.system_status == ML.MAV_STATE_ACTIVE

            companion.mav.heartbeat_send(ML.MAV_TYPE_ONBOARD_CONTROLLER, ML.MAV_AUTOPILOT_INVALID,
                                         0, 0, ML.MAV_STATE_ACTIVE)
            reply = vehicle.recv_match(type="HEARTBEAT", blocking=True, timeout=5)
            assert reply is not None, "the companion's HEARTBEAT did not reach the vehicle"
            assert (reply.get_srcSystem(), reply.get_srcComponent()) == (1, 191)
            assert reply.type == ML.MAV_TYPE_ONBOARD_CONTROLLER
            assert relay.stats.forwarded_to_vehicle >= 1 and relay.stats.errors == 0
        finally:
            vehicle.close()
            companion.close()


def collect(sock: socket.socket, quiet_s: float = 0.5) -> list[bytes]:
    """Everything that arrives until nothing has for `quiet_s`."""
    out = []
    sock.settimeout(quiet_s)
    try:
        while True:
            out.append(sock.recvfrom(65535)[0])
    except (TimeoutError, socket.timeout):
        return out
    finally:
        sock.settimeout(DEADLINE_S)


class Collector:
    """Reads a socket in a thread while the test sends (a socket's buffer
    holds only a few hundred datagrams)."""

    def __init__(self, sock: socket.socket):
        import threading
        self.got: list[bytes] = []
        self._thread = threading.Thread(target=lambda: self.got.extend(collect(sock, 1.0)), daemon=True)
        self._thread.start()

    def result(self) -> list[bytes]:
        self._thread.join(60)
        return self.got


def send_numbered(vehicle, to_relay, n: int, gap_s: float = 0.0) -> None:
    for i in range(n):
        vehicle.sendto(i.to_bytes(4, "big"), to_relay)
        if gap_s:
            time.sleep(gap_s)


def send_through(link, impairment: Impairment, n: int) -> tuple[list[bytes], RelayStats]:
    """`n` numbered datagrams from the vehicle side through the impaired relay:
    what the companion got, and the relay's counts."""
    relay, vehicle, companion, to_relay, _ = link
    relay.impair(impairment)
    reader = Collector(companion)
    send_numbered(vehicle, to_relay, n, gap_s=0.0002)
    return reader.result(), relay.stats


def test_loss_drops_about_that_share_and_counts_it(link):
    got, st = send_through(link, Impairment(loss=0.3, seed=1), 2000)
    assert st.lost_to_companion + len(got) == 2000, (st, len(got))
    assert 0.25 < st.lost_to_companion / 2000 < 0.35, st
    ids = [int.from_bytes(d, "big") for d in got]
    assert ids == sorted(ids), "loss alone keeps the order"


def test_delay_and_jitter_hold_datagrams_back_and_reorder_them(link):
    relay, vehicle, companion, to_relay, _ = link
    relay.impair(Impairment(delay_s=0.3, jitter_s=0.05, reorder=0.2, reorder_s=0.05, seed=2))
    t0 = time.monotonic()
    send_numbered(vehicle, to_relay, 200, gap_s=0.001)
    first = companion.recvfrom(65535)[0]
    assert time.monotonic() - t0 >= 0.3, "nothing arrives before the delay"
    ids = [int.from_bytes(first, "big")] + [int.from_bytes(d, "big") for d in collect(companion)]
    assert sorted(ids) == list(range(200)), "delayed, not lost"
    assert ids != sorted(ids), "jitter and reordering let later datagrams overtake"
    assert relay.stats.delayed == 200


def test_duplication_sends_extra_copies_and_a_clean_link_is_clean_again(link):
    relay, vehicle, companion, to_relay, relay_addr = link
    got, st = send_through(link, Impairment(duplicate=0.5, seed=3), 400)
    assert len(got) == 400 + st.duplicated_to_companion and 150 < st.duplicated_to_companion < 250, st
    relay.impair(Impairment())
    assert round_trip_flows(vehicle, companion, to_relay, relay_addr, b"clean")
    with pytest.raises(ValueError, match="loss must be a probability"):
        Impairment(loss=1.5)
