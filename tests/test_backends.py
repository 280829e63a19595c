"""Where many jobs run: this process, a local process pool, or Ray tasks;
the same results in the same order from each, and bad choices refused."""
import json
import socket
import subprocess
import sys

import pytest

from sitl.experiments.backends import BackendError, map_jobs, map_jobs_as_done


# a job function Ray's workers can import (this test module is not on their path): pow(3, x, m)
_job = pow
WORK = [(i, 1000 + i) for i in range(7)]
EXPECTED = [pow(3, i, 1000 + i) for i in range(7)]


def test_serial_and_pool_give_the_results_in_job_order_with_progress():
    ticks = []
    assert list(map_jobs(_job, 3, WORK, 1, lambda: ticks.append(1))) == EXPECTED
    assert list(map_jobs(_job, 3, WORK, 2, lambda: ticks.append(1))) == EXPECTED
    assert len(ticks) == 14


def test_jobs_of_several_setups_share_the_workers_and_each_gets_its_own_setup():
    """(setup index, x, m) -> pow(setups[i], x, m), each job's index handed back with it."""
    setups = [3, 5]
    work = [(i % 2, i, 1000 + i) for i in range(9)]
    for jobs in (1, 2):
        got = dict(map_jobs_as_done(_job, setups, work, jobs))
        assert got == {k: pow(setups[s], x, m) for k, (s, x, m) in enumerate(work)}


@pytest.mark.slow
def test_ray_tasks_on_a_local_instance_give_the_same_results_in_order():
    ticks = []
    assert list(map_jobs(_job, 3, WORK, 2, lambda: ticks.append(1), "ray")) == EXPECTED
    assert len(ticks) == 7


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_bad_choices_are_refused_with_what_was_wrong():
    with pytest.raises(BackendError, match="unknown backend 'spark'"):
        list(map_jobs(_job, 3, WORK, 1, backend="spark"))
    with pytest.raises(BackendError, match="--address is for --backend ray"):
        list(map_jobs(_job, 3, WORK, 1, address="127.0.0.1:6379"))
    port = _closed_port()
    with pytest.raises(BackendError, match=f"127.0.0.1:{port}: cannot reach a Ray cluster"):
        list(map_jobs(_job, 3, WORK, 1, backend="ray", address=f"127.0.0.1:{port}"))
    with pytest.raises(BackendError, match="expected HOST:PORT"):
        list(map_jobs(_job, 3, WORK, 1, backend="ray", address="head-node"))


def sitl(*args):
    return subprocess.run([sys.executable, "-m", "sitl.cli", *args], capture_output=True, text=True, timeout=900)


TIMING = {"wall_s", "decision_ms_p50", "decision_ms_p99", "backend"}


@pytest.mark.slow
def test_self_play_on_ray_writes_the_summary_the_local_backend_writes(tmp_path):
    runs = {}
    for backend in ("local", "ray"):
        out = tmp_path / backend
        r = sitl("selfplay", "--agents", "2", "--episodes", "2", "--seed", "9", "--jobs", "2",
                 "--backend", backend, "--plots", "0", "--out", str(out))
        assert r.returncode == 0, r.stderr
        runs[backend] = json.loads((out / "summary.json").read_text())
        assert runs[backend]["backend"] == backend
    local, ray = ({k: v for k, v in s.items() if k not in TIMING} for s in runs.values())
    assert local == ray
    episodes = [[{k: v for k, v in a.items() if k != "decision_ms"} for a in json.loads(line)["agents"]]
                for b in ("local", "ray") for line in (tmp_path / b / "episodes.jsonl").read_text().splitlines()]
    assert episodes[:2] == episodes[2:]


@pytest.mark.slow
def test_gen_data_on_ray_writes_the_same_scenes(tmp_path):
    for backend in ("local", "ray"):
        r = sitl("gen-data", "--hours", "0.3", "--seed", "3", "--jobs", "2", "--backend", backend,
                 "--out", str(tmp_path / backend))
        assert r.returncode == 0, r.stderr
    names = sorted(p.relative_to(tmp_path / "local") for p in (tmp_path / "local").rglob("*.txt"))
    assert names
    for name in names:
        assert (tmp_path / "local" / name).read_text() == (tmp_path / "ray" / name).read_text()


def test_the_command_line_refuses_a_bad_backend_or_address_in_one_line(tmp_path):
    r = sitl("selfplay", "--backend", "spark", "--out", str(tmp_path))
    assert r.returncode == 2 and "invalid choice: 'spark'" in r.stderr and "Traceback" not in r.stderr
    port = _closed_port()
    r = sitl("selfplay", "--episodes", "1", "--backend", "ray", "--address", f"127.0.0.1:{port}",
             "--out", str(tmp_path))
    assert r.returncode == 2 and "cannot reach a Ray cluster" in r.stderr and "Traceback" not in r.stderr
