"""MAVLink 2 signing: the key file, timestamps that survive a restart, and a
SITL that requires signatures, against the companion and against clients
signed (or not) by pymavlink's own signing."""
from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys

import pytest

from companion.config import params_path
from companion.link import signing
from companion.link.mavlink import ML, PLANE_MODES, LinkError
from companion.link.vehicle import LinkConfig, MavlinkVehicle
from companion.airspace.airport import load_airport
from sitl_harness import ROOT, Client, free_udp_port, scenario_file, start_sitl, stop_sitl


def keyfile(tmp_path, name="key", passphrase="correct horse battery staple"):
    path = tmp_path / name
    signing.write_key(path, signing.new_key(passphrase))
    return path


def test_a_key_file_is_64_hex_digits_readable_by_its_owner_only(tmp_path):
    path = keyfile(tmp_path)
    assert oct(path.stat().st_mode & 0o777) == "0o600"
    # MAVProxy's `signing setup PASSPHRASE` key: both ends can be given the same words
    from MAVProxy.modules.mavproxy_signing import SigningModule
    assert signing.load_key(path) == SigningModule.passphrase_to_key(None, "correct horse battery staple")
    with pytest.raises(LinkError, match="not overwritten"):
        signing.write_key(path, signing.new_key())
    os.chmod(path, 0o644)
    with pytest.raises(LinkError, match=r"readable by others \(mode 644\); chmod 600"):
        signing.load_key(path)
    short = tmp_path / "short"
    short.write_text("abcd\n")
    os.chmod(short, 0o600)
    with pytest.raises(LinkError, match="expected 64 hex digits"):
        signing.load_key(short)
    with pytest.raises(LinkError, match="no such file"):
        signing.load_key(tmp_path / "missing")


def test_a_restarted_companion_signs_above_everything_it_sent_before(tmp_path):
    """The timestamp is kept beside the key: after a restart, even with the
    computer's clock set back, nothing sent before can be replayed as new."""
    key = keyfile(tmp_path)
    ap = load_airport()
    url = f"udpout:127.0.0.1:{free_udp_port()}"
    first = MavlinkVehicle(LinkConfig(url, signing_key=key), ap.frame, ap.field_elevation)
    for _ in range(50):
        first.heartbeat()
    first.conn.mav.signing.timestamp += 10 ** 9          # as if it had flown for hours past the wall clock
    first.heartbeat()
    last_sent = first.conn.mav.signing.timestamp
    first.close()
    again = MavlinkVehicle(LinkConfig(url, signing_key=key), ap.frame, ap.field_elevation)
    try:
        assert again.conn.mav.signing.timestamp > last_sent
    finally:
        again.close()


def test_every_reconnection_signs_on_the_same_link_id(tmp_path):
    """ArduPilot accepts at most 16 signing streams (system, component, link
    id) in one boot and never forgets one: a new link id at every reopening of
    a dropping link would be refused after ~15 outages."""
    key = keyfile(tmp_path)
    ap = load_airport()
    link = MavlinkVehicle(LinkConfig(f"udpout:127.0.0.1:{free_udp_port()}", signing_key=key), ap.frame,
                          ap.field_elevation)
    try:
        ids, stamps = set(), []
        for _ in range(20):
            link.heartbeat()
            ids.add(link.conn.mav.signing.link_id)
            stamps.append(link.conn.mav.signing.timestamp)
            link.open()                               # as the loop does while the link is down
        assert ids == {signing.LINK_ID}
        assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps), "and the timestamps keep rising"
    finally:
        link.close()


def config_with(tmp_path, key) -> os.PathLike:
    cfg = tmp_path / "companion.toml"
    cfg.write_text(params_path("companion.toml").read_text()
                   .replace('signing_key = ""', f'signing_key = "{key}"' if key else 'signing_key = ""'))
    return cfg


def check(port, config, listen=10.0):
    return subprocess.run([sys.executable, "-m", "companion.cli", "check", "--connect", f"udpin:127.0.0.1:{port}",
                           "--config", str(config), "--listen", str(listen)], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)


def signed_client(port, key: bytes | None) -> Client:
    c = Client(f"udpin:127.0.0.1:{port}", sysid=255, compid=190)
    if key is not None:
        c.conn.setup_signing(key, sign_outgoing=True)      # pymavlink's own signing
    return c


def test_a_sitl_that_requires_signatures_refuses_and_counts_the_rest(tmp_path):
    key_path = keyfile(tmp_path)
    key = signing.load_key(key_path)
    port = free_udp_port()
    scen = scenario_file(tmp_path / "s.toml", f"udpout:127.0.0.1:{port}", traffic=1, duration=600,
                         extra="")
    scen.write_text(scen.read_text() + f'\n[mavlink]\nsigning_key = "{key_path}"\n')
    proc = start_sitl(scen, tmp_path / "out", "--realtime")
    try:
        ok = check(port, config_with(tmp_path, key_path))
        assert ok.returncode == 0, ok.stdout + ok.stderr
        assert "PASS  stream requests" in ok.stdout

        unsigned = check(port, config_with(tmp_path, None))
        assert unsigned.returncode == 1, unsigned.stdout
        assert "FAIL  stream requests" in unsigned.stdout and "unanswered" in unsigned.stdout

        for client_key, expect_ack in ((hashlib.sha256(b"wrong").digest(), False), (key, True)):
            c = signed_client(port, client_key)
            try:
                c.pump(1.0)
                c.acks.clear()
                c.conn.mav.command_long_send(1, 1, ML.MAV_CMD_DO_SET_MODE, 0, ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                             PLANE_MODES["LOITER"], 0, 0, 0, 0, 0)
                c.acked(ML.MAV_CMD_DO_SET_MODE, 2.0)
                acked = [a for a in c.acks if a.command == ML.MAV_CMD_DO_SET_MODE]
                assert bool(acked) == expect_ack, (client_key == key, acked)
                if expect_ack:
                    assert acked[0].result == ML.MAV_RESULT_ACCEPTED
            finally:
                c.close()

        # ArduPilot's 16 signing streams: a client on a new link id each time is refused at the 17th
        # stream (the check and the right-key client above already hold some)
        answered = []
        for link_id in range(10, 30):
            c = signed_client(port, None)
            c.conn.setup_signing(key, sign_outgoing=True, link_id=link_id)
            try:
                c.pump(0.3)
                c.acks.clear()
                c.conn.mav.command_long_send(1, 1, ML.MAV_CMD_REQUEST_MESSAGE, 0, ML.MAVLINK_MSG_ID_HOME_POSITION,
                                             0, 0, 0, 0, 0, 0)
                answered.append(c.acked(ML.MAV_CMD_REQUEST_MESSAGE, 1.5))
            finally:
                c.close()
        assert answered[0] and not answered[-1], answered
        assert answered == sorted(answered, reverse=True), "refused from the 17th stream on, for good"
    finally:
        stop_sitl(proc)
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    counts = next(a for a in summary["aircraft"] if a.get("mavlink"))["mavlink"]["signing"]
    assert counts["signed_ok"] > 0, counts
    assert counts["unsigned_refused"] > 0, counts      # the unsigned check's requests and heartbeats
    assert counts["bad_signature"] > 0, counts         # the wrong key's
