"""Broken configuration files: the error names the file, the key and what was expected."""
import re

import pytest

from companion.config import ConfigError, params_path
from companion.sorts import load_planner_params
from sitl.experiments.config import SelfPlayConfig


def edited(tmp_path, name, old, new):
    src = params_path(name)
    dst = tmp_path / name.replace("/", "_")
    text = src.read_text()
    assert re.search(old, text, flags=re.M), f"{old!r} not in {name}"
    dst.write_text(re.sub(old, new, text, count=1, flags=re.M))
    return dst


@pytest.mark.parametrize("old, new, message", [
    (r"^simulations = 50", "", r"key 'mcts.simulations': missing"),
    (r"^simulations = 50", 'simulations = "fifty"', r"key 'mcts.simulations': expected an integer"),
    (r"^c2 = 5.0", "c2 = -1.0", r"key 'mcts.c2': must be >= 0"),
    (r"^c1 = 2.0", "c1 = 2.0\nc3 = 1.0", r"key 'mcts.c3': unknown key"),
    (r"^airspeeds_kt = .*", "airspeeds_kt = [60, 0]", r"key 'primitives.airspeeds_kt': airspeeds must be positive"),
    (r"^sample_interval_s = 1.0", "sample_interval_s = 3.0", r"key 'primitives.sample_interval_s': must divide"),
    (r"^model = \"learned\"", 'model = "oracle"', r"key 'social.model': must be one of"),
    (r"^lambda = 0.3", "lambda = 1.5", r"key 'ablation.lambda': must be <= 1"),
    (r"^robust_first_move = false", 'robust_first_move = "yes"',
     r"key 'mcts.robust_first_move': expected true or false"),
])
def test_sorts_toml_errors(tmp_path, old, new, message):
    f = edited(tmp_path, "sorts.toml", old, new)
    with pytest.raises(ConfigError, match=re.escape(str(f)) + ": " + message):
        load_planner_params(f)


def test_missing_section(tmp_path):
    f = edited(tmp_path, "sorts.toml", r"^\[ablation\]\nlambda = 0.3.*$", "")
    with pytest.raises(ConfigError, match=r"key 'ablation': missing"):
        load_planner_params(f)


def test_selfplay_toml_errors(tmp_path):
    f = edited(tmp_path, "selfplay.toml", r"^height_ft_agl = .*", "height_ft_agl = [1700, 1300]")
    with pytest.raises(ConfigError, match=r"key 'spawn.height_ft_agl': expected \[low, high\]"):
        SelfPlayConfig.load(f)
    f = edited(tmp_path, "selfplay.toml", r"^max_steps = 100", "max_steps = 0")
    with pytest.raises(ConfigError, match=r"key 'episode.max_steps': must be >= 1"):
        SelfPlayConfig.load(f)


def test_a_directory_is_not_a_config(tmp_path):
    with pytest.raises(ConfigError, match="is a directory"):
        load_planner_params(tmp_path)


def test_every_section_of_the_planner_file_reaches_the_planner(tmp_path):
    """Each setting changed in the file is the planner's (a section parsed but
    lost on the way, as [sequencing] once was, would fly the defaults)."""
    import math
    edits = [(r"^background_check = true", "background_check = false"),
             (r"^enabled = true(\s+#[^\n]*)?\nhorizon_s = 40", "enabled = false\nhorizon_s = 35"),
             (r"^landing_gap_s = 30", "landing_gap_s = 45"),
             (r"^stabilised_floor = false", "stabilised_floor = true"),
             (r"^enabled = true\nmax_orbits = 2", "enabled = false\nmax_orbits = 1"),
             (r"^bank_deg = 20", "bank_deg = 25"),
             (r"^period_s = 1 ", "period_s = 2 "),
             (r"^lambda = 0.3", "lambda = 0.4")]
    text = params_path("sorts.toml").read_text()
    for old, new in edits:
        assert re.search(old, text, flags=re.M), f"{old!r} not in sorts.toml"
        text = re.sub(old, new, text, count=1, flags=re.M)
    f = tmp_path / "sorts.toml"
    f.write_text(text)
    p = load_planner_params(f)
    assert p.mcts.background_check is False
    assert p.guard.enabled is False and p.guard.horizon_s == 35
    assert p.landing_gap_s == 45 and p.stabilised_floor is True
    assert p.sequencing.enabled is False and p.sequencing.max_orbits == 1
    assert p.sequencing.bank == pytest.approx(math.radians(25))
    assert p.daa.period_s == 2 and p.ablation_lambda == 0.4
    assert p.stabilised_height == 0.0 and p.final_speed_cap == 0.0   # set only for an aircraft type


def test_shipped_files_load():
    assert load_planner_params().primitives.size == 252
    assert SelfPlayConfig.load().spawn_radius == 10000
