"""The `companion` command: cost maps and the benchmark."""
import json
import subprocess
import sys


def companion(*args):
    return subprocess.run([sys.executable, "-m", "companion.cli", *args], capture_output=True,
                          text=True, timeout=900)


def test_costmap_command_and_bench_with_it(tmp_path):
    f = tmp_path / "cm.npz"
    r = companion("costmap", "--out", str(f))
    assert r.returncode == 0, r.stderr
    assert f.exists() and "generated pattern arrivals" in r.stdout
    r = companion("bench", "--decisions", "4", "--agents", "2", "--costmap", str(f))
    assert r.returncode == 0, r.stderr
    report = json.loads(r.stdout)
    case = report["cases"]["2_agents"]
    assert case["decisions"] == 4 and 0 < case["p50_ms"] <= case["p99_ms"] <= case["max_ms"]
    assert report["simulations"] == 50


def test_bench_refuses_bad_arguments():
    r = companion("bench", "--agents", "two")
    assert r.returncode == 2 and "--agents" in r.stderr and "Traceback" not in r.stderr


def test_costmap_refuses_a_missing_trajair_folder(tmp_path):
    r = companion("costmap", "--out", str(tmp_path / "x.npz"), "--trajair", str(tmp_path / "nope"))
    assert r.returncode == 2 and "not a directory of TrajAir" in r.stderr
