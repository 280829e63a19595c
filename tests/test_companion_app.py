"""The companion app as a user runs it: `companion demo`, its plot and
replay, a killed companion's records, a dead link, and bad input (config,
URL, log folders) refused in one line without a traceback."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from companion.app.config import CompanionConfig
from companion.app.run import run
from companion.autonomy.pilot import NEW_CIRCUIT
from companion.config import ConfigError, params_path
from companion_harness import Aircraft, Flight, Scenario, read_records
from sitl_harness import ROOT, free_udp_port


def companion(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "companion.cli", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "demo"
    res = companion("demo", "--out", str(out), timeout=600)
    return out, res


@pytest.mark.slow
def test_companion_demo_lands_safely_and_writes_its_outputs(demo_run):
    out, res = demo_run
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert "LANDED SAFELY" in res.stdout
    assert "| N172SC | companion (MAVLink) | landed |" in res.stdout
    summary = json.loads((out / "summary.json").read_text())
    assert summary["landed"] and summary["safe"] and summary["los_s"] == 0 and summary["nmac_s"] == 0
    assert summary["companion"]["decisions"] >= 5
    png = out / "flight.png"
    assert png.is_file() and png.stat().st_size > 20_000
    for f in ("companion/decisions.jsonl", "companion/flight.tlog", "sitl/summary.json", "sitl/trajectory.csv"):
        assert (out / f).is_file(), f


@pytest.mark.slow
def test_replay_reproduces_every_decision_of_the_demo(demo_run):
    out, _ = demo_run
    # the demo's flight goes around (the runway occupied): the replay must follow the climb-out
    # and the circuit after it to match every decision made after the go-around
    events = [json.loads(line).get("what", "") for line in (out / "companion" / "decisions.jsonl").open()
              if '"event"' in line]
    assert NEW_CIRCUIT in events, events
    res = companion("replay", str(out / "companion"))
    assert res.returncode == 0, res.stderr
    report = json.loads(res.stdout)
    assert report["decisions"] >= 5 and report["matched"] == report["decisions"], report


@pytest.mark.slow
def test_plot_draws_a_flight_from_its_log_folder(demo_run, tmp_path):
    out, _ = demo_run
    png = tmp_path / "again.png"
    res = companion("plot", str(out / "companion"), "--out", str(png))
    assert res.returncode == 0, res.stderr
    assert png.is_file() and png.stat().st_size > 20_000
    into = tmp_path / "pictures"
    into.mkdir()
    res = companion("plot", str(out / "companion"), "--out", str(into))
    assert res.returncode == 0 and res.stdout.strip() == str(into / "flight.png") and (into / "flight.png").is_file()


@pytest.mark.slow
def test_pymavlink_log_tools_read_the_companions_tlog(demo_run):
    out, _ = demo_run
    res = subprocess.run([sys.executable, "-m", "pymavlink.tools.mavlogdump", "--types", "COMMAND_INT",
                          str(out / "companion" / "flight.tlog")], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.count("COMMAND_INT") > 100 and "command : 43002" in res.stdout


@pytest.mark.slow
def test_a_killed_companion_loses_no_record(tmp_path, costmap):
    cm = tmp_path / "costmap.npz"
    costmap.save(cm)
    f = Flight(tmp_path, Scenario(traffic=[Aircraft("T1", "pattern", 230, 5, 2800, 95)]), cm)
    f.start()
    try:
        f.wait_for("six decisions", lambda r: r["type"] == "decision" and r["t"] >= 100)
        f.companion.send_signal(signal.SIGKILL)
        f.companion.wait(10)
    finally:
        f.stop()
    lines = (f.log_dir / "decisions.jsonl").read_text().splitlines()
    records = [json.loads(line) for line in lines]          # every line whole: nothing cut short
    decisions = [r for r in records if r["type"] == "decision"]
    assert len(decisions) >= 6 and all(r["scene"]["agents"] for r in decisions)
    assert [r["t"] for r in decisions] == sorted(r["t"] for r in decisions)
    assert records[0]["type"] == "header" and not any(r["type"] == "summary" for r in records)


def test_a_dead_link_waits_connecting_and_stops_cleanly(tmp_path):
    port = free_udp_port()
    res = companion("run", "--connect", f"udpin:127.0.0.1:{port}", "--log-dir", str(tmp_path / "log"),
                    "--max-wall", "5")
    assert res.returncode == 0, res.stderr
    assert "Traceback" not in res.stdout + res.stderr
    summary = json.loads((tmp_path / "log" / "summary.json").read_text())
    assert summary["state"] == "CONNECTING" and summary["decisions"] == 0
    assert summary["stopped_by"] == "time limit"
    assert [r["type"] for r in read_records(tmp_path / "log")][:1] == ["header"]


def test_sigterm_stops_the_companion_with_its_summary(tmp_path):
    port = free_udp_port()
    proc = subprocess.Popen([sys.executable, "-m", "companion.cli", "run", "--connect", f"udpin:127.0.0.1:{port}",
                             "--log-dir", str(tmp_path / "log")], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 60
    while not (tmp_path / "log" / "decisions.jsonl").exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(1.0)
    proc.terminate()
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0, out
    assert json.loads((tmp_path / "log" / "summary.json").read_text())["stopped_by"] == "SIGTERM"


def test_a_stop_during_the_set_up_ends_cleanly_and_opens_nothing(tmp_path, capsys):
    """systemd or Ctrl-C in the seconds of planning set-up: a clean exit, no log folder, no link."""
    before = signal.getsignal(signal.SIGTERM)      # not always the default in a test worker

    def stop_once_handled():
        while signal.getsignal(signal.SIGTERM) is before:     # until run() has its own
            time.sleep(0.001)
        os.kill(os.getpid(), signal.SIGTERM)
    threading.Thread(target=stop_once_handled, daemon=True).start()
    rc = run(f"udpin:127.0.0.1:{free_udp_port()}", CompanionConfig.load(), tmp_path / "log")
    assert rc == 0 and "stopped by SIGTERM during set-up" in capsys.readouterr().out
    assert not (tmp_path / "log").exists()
    assert signal.getsignal(signal.SIGTERM) == before


@pytest.mark.parametrize("url, why", [("carrier-pigeon:1:2", "unknown MAVLink URL"),
                                      ("udpout:no-such-host.invalid:14550", "cannot resolve host"),
                                      ("udpin:127.0.0.1:99999", "HOST:PORT")])
def test_a_bad_url_is_one_clear_line(tmp_path, url, why):
    res = companion("run", "--connect", url, "--log-dir", str(tmp_path / "log"), "--max-wall", "5")
    assert res.returncode == 2 and why in res.stderr and "Traceback" not in res.stderr


def _config(tmp_path, old: str, new: str):
    text = params_path("companion.toml").read_text()
    assert old in text
    p = tmp_path / "companion.toml"
    p.write_text(text.replace(old, new, 1))
    return p


@pytest.mark.parametrize("old, new, key", [
    ('engage = "on_guided"', 'engage = "sometimes"', "engagement.engage"),
    ("deadline_s = 2.0", "deadline_s = 'soon'", "planning.deadline_s"),
    ("nearest = 4", "nearest = 4\nclosest = 2", "traffic.closest"),
    ('own_icao = ""', 'own_icao = "XYZ"', "traffic.own_icao"),
    ('file = "airports/kbtp.toml"', 'file = "airports/nowhere.toml"', "airport.file"),
    ("heartbeat_timeout_s = 3.0", "heartbeat_timeout_s = -1", "link.heartbeat_timeout_s"),
    ('runway = "auto"', 'runway = "27"', "airport.runway"),
    ("nearest = 4", "nearest = 0", "traffic.nearest"),
    ('resume_from_modes = ["LOITER"]', 'resume_from_modes = ["HOVER"]', "engagement.resume_from_modes"),
    ('after_restart = "resume"', 'after_restart = "maybe"', "engagement.after_restart"),
    ("restart_window_s = 600", "restart_window_s = 1", "engagement.restart_window_s"),
    ("vertical_weight = 5", "vertical_weight = -1", "traffic.vertical_weight"),
    ('response = "default"', 'response = "jet"', "aircraft.response"),
])
def test_config_errors_name_the_file_and_key(tmp_path, old, new, key):
    path = _config(tmp_path, old, new)
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")) as exc:
        CompanionConfig.load(path)
    assert str(path) in str(exc.value)
    res = companion("run", "--connect", "udpin:127.0.0.1:14999", "--config", str(path))
    assert res.returncode == 2 and key in res.stderr and "Traceback" not in res.stderr


def test_a_response_the_aircraft_file_does_not_have_is_refused_before_anything_starts(tmp_path):
    res = companion("run", "--connect", "udpin:127.0.0.1:14999", "--response", "jet",
                    "--log-dir", str(tmp_path / "logs"))
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert "--response jet" in res.stderr and "no response of that name" in res.stderr
    assert not (tmp_path / "logs").exists(), "no log folder for a refused start"


def test_the_shipped_config_loads():
    cfg = CompanionConfig.load()
    assert cfg.loop.engage == "on_guided" and cfg.traffic.nearest == 4 and cfg.planner == "sorts"


def test_the_example_aircraft_config_loads_and_differs_only_in_key_logs_and_response():
    from companion.config import params_path
    cfg = CompanionConfig.load(params_path("examples/companion-aircraft.toml"))
    shipped = CompanionConfig.load()
    assert str(cfg.signing_key) == "/etc/sorts/signing.key" and str(cfg.log_dir) == "/var/log/sorts"
    assert cfg.response == "arduplane" and shipped.response == "default"
    assert (cfg.loop, cfg.traffic, cfg.planner, cfg.airport) == (shipped.loop, shipped.traffic, shipped.planner,
                                                                shipped.airport)


def test_a_log_folder_holding_a_flight_or_a_file_is_refused(tmp_path):
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "decisions.jsonl").write_text('{"type": "header"}\n')
    (tmp_path / "afile").write_text("x")
    for folder, why in (("old", "already holds a flight"), ("afile", "is a file")):
        res = companion("run", "--connect", "udpin:127.0.0.1:14999", "--log-dir", str(tmp_path / folder))
        assert res.returncode == 2 and why in res.stderr and "Traceback" not in res.stderr


@pytest.mark.parametrize("args, says", [(["--connect", "udpin:0.0.0.0:abc"], "expected udpin:HOST:PORT"),
                                        (["--connect", "udpin:127.0.0.1:14999", "--params", "none.toml"],
                                         "none.toml: file not found")])
def test_a_refused_start_leaves_no_log_folder(tmp_path, args, says):
    res = companion("run", *args, "--log-dir", str(tmp_path / "flight"))
    assert res.returncode == 2 and says in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "flight").exists()


@pytest.mark.parametrize("args, message", [(["--crowd", "-2"], "--crowd must be within 0..500"),
                                           (["--speedup", "0"], "--speedup must be within (0, 1000]")])
def test_demo_refuses_a_bad_crowd_or_pace(tmp_path, args, message):
    r = companion("demo", "--out", str(tmp_path / "d"), *args)
    assert r.returncode == 2 and message in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "d").exists(), "refused before anything was written"


def test_demo_will_not_empty_a_folder_it_did_not_write(tmp_path):
    (tmp_path / "precious.txt").write_text("keep me")
    res = companion("demo", "--out", str(tmp_path))
    assert res.returncode == 2 and "not empty" in res.stderr
    assert (tmp_path / "precious.txt").read_text() == "keep me"


def test_plot_and_replay_refuse_a_folder_that_is_not_a_flight(tmp_path):
    for cmd in ("plot", "replay"):
        res = companion(cmd, str(tmp_path))
        assert res.returncode == 2 and "no decisions.jsonl" in res.stderr and "Traceback" not in res.stderr
    (tmp_path / "decisions.jsonl").write_text('{"type": "header"}\nnot json\n{"type": "state"}\n')
    res = companion("replay", str(tmp_path))
    assert res.returncode == 2 and "line 2" in res.stderr


def test_a_truncated_last_record_is_skipped(tmp_path):
    from companion.app.records import read_records as read
    (tmp_path / "decisions.jsonl").write_text('{"type": "header"}\n{"type": "state", "t": 1}\n{"type": "deci')
    assert [r["type"] for r in read(tmp_path)] == ["header", "state"]


def _flight_folder(root, name, url, states, summary=None, cut_short=False, t=120.0):
    folder = root / name
    folder.mkdir()
    lines = [{"type": "header", "connect": url}, {"type": "reference", "t": 1.0, "runway": "08"}]
    lines += [{"type": "state", "t": 1.0 + k, "from": a, "to": b} for k, (a, b) in enumerate(states)]
    lines.append({"type": "decision", "t": t})
    text = "".join(json.dumps(x) + "\n" for x in lines)
    (folder / "decisions.jsonl").write_text(text + ('{"type": "stat' if cut_short else ""))
    if summary is not None:
        (folder / "summary.json").write_text(json.dumps(summary))
    return folder


def test_a_restart_finds_the_flight_a_killed_companion_left_on_its_link(tmp_path):
    """The newest folder beside the new one, over the same URL, that has no
    summary (killed: its last line may be cut short) or one that says a
    signal stopped it in flight; never a landed flight, another link's, or
    one that never flew."""
    from companion.app.restart import unfinished_flight
    url = "udpin:0.0.0.0:14550"
    flying = [("CONNECTING", "WAITING"), ("WAITING", "FLYING")]
    _flight_folder(tmp_path, "a-landed", url, flying + [("FLYING", "LANDING"), ("LANDING", "LANDED")],
                   summary={"state": "LANDED", "stopped_by": "landed"})
    _flight_folder(tmp_path, "b-other-link", "udpin:0.0.0.0:14551", flying)
    _flight_folder(tmp_path, "c-never-flew", url, [("CONNECTING", "WAITING")])
    killed = _flight_folder(tmp_path, "d-killed", url, flying + [("FLYING", "FAILSAFE")], cut_short=True)
    new = tmp_path / "e-new"
    found = unfinished_flight(tmp_path, url, new, 600)
    assert found is not None and found.folder == str(killed)
    assert (found.state, found.runway, found.t) == ("FLYING", "08", 120.0), "where it was before the failsafe"
    time.sleep(0.05)
    stopped = _flight_folder(tmp_path, "f-sigterm", url, flying + [("FLYING", "LANDING")],
                             summary={"state": "LANDING", "stopped_by": "SIGTERM"}, t=300.0)
    found = unfinished_flight(tmp_path, url, new, 600)
    assert found.folder == str(stopped) and found.state == "LANDING"
    assert unfinished_flight(tmp_path, "tcp:127.0.0.1:5760", new, 600) is None
    assert unfinished_flight(tmp_path / "nowhere", url, new, 600) is None
