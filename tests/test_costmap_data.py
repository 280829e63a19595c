"""Cost map and TrajAir files."""
import dataclasses
import math

import numpy as np
import pytest

from companion.airspace.airport import PatternRules
from companion.airspace.arrivals import ring_arrival
from companion.sorts import CostMap, CostMapError
from companion.trajair import TrajAirError, from_local_track, read_trajair_file


def test_pattern_is_worth_more_than_empty_sky(costmap, airport, rules):
    rw = airport.runway("26")
    ri = airport.runway_index("26")
    start = ring_arrival(airport, math.radians(180), 10000, 450, rules.enroute_speed)
    path = airport.pattern_path(rw, start, rules)
    on = costmap.value(path.points[1:], path.track[:-1], ri)
    assert on.mean() > 0.3
    far = np.array([[9000.0, 9000.0, airport.field_elevation + 2500.0]])
    assert costmap.value(far, np.array([0.0]), ri)[0] < 0.05
    # the same places flown the other way round are worth much less
    against = costmap.value(path.points[1:], path.track[:-1] + math.pi, ri)
    assert against.mean() < 0.5 * on.mean()
    assert 0.0 <= costmap.grid.min() and costmap.grid.max() == pytest.approx(1.0)


def test_runway_keepout_except_when_landing(costmap, airport):
    rw = airport.runway("26")
    ri = airport.runway_index("26")
    e, n = rw.from_runway(700.0, 0.0)
    low = np.array([[float(e), float(n), airport.field_elevation + 60.0]])
    assert costmap.keepout(low, np.array([rw.heading + math.pi / 2]), ri)[0]   # crossing low
    assert not costmap.keepout(low, np.array([rw.heading]), ri)[0]            # landing on it
    high = low + np.array([[0.0, 0.0, 600.0]])
    assert not costmap.keepout(high, np.array([rw.heading + math.pi / 2]), ri)[0]


def test_costmap_file_round_trip_and_refusals(costmap, airport, params, tmp_path, rules):
    f = tmp_path / "kbtp.npz"
    costmap.save(f)
    back = CostMap.load(f, airport, params.costmap)
    assert back.grid.shape == costmap.grid.shape
    assert np.max(np.abs(back.grid - costmap.grid)) < 1e-4
    (tmp_path / "junk.npz").write_bytes(b"not a zip at all")
    with pytest.raises(CostMapError, match="junk.npz: not a readable cost map"):
        CostMap.load(tmp_path / "junk.npz", airport, params.costmap)
    with pytest.raises(CostMapError, match="not found"):
        CostMap.load(tmp_path / "missing.npz", airport, params.costmap)
    from dataclasses import replace
    other = replace(airport, icao="KXYZ")
    with pytest.raises(CostMapError, match="made for KBTP"):
        CostMap.load(f, other, params.costmap)


def _write_trajair(path, rows):
    path.write_text("\n".join(" ".join(str(v) for v in r) for r in rows) + "\n")


def test_trajair_reader_and_costmap_from_recorded_tracks(airport, rules, params, tmp_path):
    rw = airport.runway("08")
    start = ring_arrival(airport, math.radians(300), 9000, 450, rules.enroute_speed)
    path = airport.pattern_path(rw, start, rules)
    km = from_local_track(airport.trajair_frame, path.points)
    rows = [(i, 7, round(x, 4), round(y, 4), round(z, 4), 3.0, 0.5) for i, (x, y, z) in enumerate(km)]
    folder = tmp_path / "train"
    folder.mkdir()
    _write_trajair(folder / "scene1.txt", rows)
    table = read_trajair_file(folder / "scene1.txt")
    frames, xyz, wind = table.tracks()[7]
    assert len(frames) == len(path.points) and np.allclose(xyz, km, atol=1e-4)
    small = replace_params(params, arrival_distances_m=(), arrival_heights=())
    cm = CostMap.build(airport, rules, small, [folder])
    assert "1 TrajAir tracks" in cm.meta["sources"][-1]
    ri = airport.runway_index("08")      # headwind > 0 along +x: runway 08 in use
    assert cm.value(path.points[1:], path.track[:-1], ri).mean() > 0.3
    assert cm.value(path.points[1:], path.track[:-1], airport.runway_index("26")).max() == 0.0


def replace_params(params, **kw):
    from dataclasses import replace
    cm = params.costmap
    return replace(cm, arrival_distances=kw.get("arrival_distances_m", cm.arrival_distances),
                   arrival_heights=kw.get("arrival_heights", cm.arrival_heights))


@pytest.mark.parametrize("text, message", [
    ("1 7 0.1 0.2 0.8 1.0 0.0\n2 7 0.1 0.2\n", "line 2: expected 7 columns"),          # truncated
    ("1 7 0.1 0.2 0.8 1.0 0.0\n2 7 0.1 abc 0.8 1.0 0.0\n", "line 2: not a number"),
    ("1 7 0.1 0.2 nan 1.0 0.0\n", "line 1: non-finite"),
    ("1.5 7 0.1 0.2 0.8 1.0 0.0\n", "line 1: Frame and ID must be integers"),
    ("\n\n", "no data rows"),
])
def test_malformed_trajair_files_name_file_and_line(tmp_path, text, message):
    f = tmp_path / "bad.txt"
    f.write_text(text)
    with pytest.raises(TrajAirError, match=f"bad.txt: {message}"):
        read_trajair_file(f)


def test_binary_trajair_file_is_refused(tmp_path):
    f = tmp_path / "bin.txt"
    f.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(TrajAirError, match="cannot read"):
        read_trajair_file(f)


def test_recorded_trajair_track_as_a_reference(airport, rules, tmp_path):
    from companion.trajair import reference_from_file
    rw = airport.runway("26")
    start = ring_arrival(airport, math.radians(30), 8000, 450, rules.enroute_speed)
    generated = airport.pattern_path(rw, start, rules)
    km = from_local_track(airport.trajair_frame, generated.points)
    f = tmp_path / "one.txt"
    _write_trajair(f, [(100 + i, 3, x, y, z, -2.0, 0.0) for i, (x, y, z) in enumerate(km)])
    ref = reference_from_file(f, airport.trajair_frame, runway="26")
    assert np.allclose(ref.points, generated.points, atol=1e-6)
    assert ref.time[-1] == pytest.approx(len(km) - 1, abs=1.0)
    assert rw.gate_crossing(ref.points[None], rules.gate, airport.field_elevation)[0] > 0
    two = tmp_path / "two.txt"
    _write_trajair(two, [(1, 3, 0, 0, 0.5, 0, 0), (1, 4, 1, 1, 0.5, 0, 0)])
    with pytest.raises(TrajAirError, match="holds aircraft \\[3, 4\\]; say which"):
        reference_from_file(two, airport.trajair_frame)


def test_the_cached_map_is_built_once_for_what_it_is_built_from(costmap, airport, params, tmp_path, monkeypatch):
    """Keyed on content: the same airport in another file, or a planner file
    that changes only what the map does not use (c1), finds the map built;
    a map parameter (the cell) or a moved threshold builds another."""
    from companion.airspace.airport import DEFAULT_PATTERN_RULES
    from companion.config import params_path
    from companion.app import costmap_cache as cm
    from companion.sorts import DEFAULT_SORTS_PARAMS
    builds = []
    monkeypatch.setattr(CostMap, "build", staticmethod(lambda *a, **k: builds.append(a) or costmap))
    airport_file = params_path("airports", "kbtp.toml")
    first = cm.cached_map(airport_file, DEFAULT_PATTERN_RULES, DEFAULT_SORTS_PARAMS, tmp_path)
    again = cm.cached_map(airport_file, DEFAULT_PATTERN_RULES, DEFAULT_SORTS_PARAMS, tmp_path)
    assert first == again and first.is_file() and len(builds) == 1
    assert not list(tmp_path.glob("*.tmp"))
    loaded = CostMap.load(first, airport, params.costmap)
    assert np.array_equal(loaded.grid, costmap.grid)
    search = tmp_path / "sorts.toml"
    search.write_text(DEFAULT_SORTS_PARAMS.read_text().replace("c1 = 2.0", "c1 = 2.5"))
    copy = tmp_path / "same-field.toml"
    copy.write_text(airport_file.read_text())
    assert cm.cached_map(copy, DEFAULT_PATTERN_RULES, search, tmp_path) == first and len(builds) == 1
    cell = tmp_path / "cell.toml"
    text = DEFAULT_SORTS_PARAMS.read_text()
    assert "cell_m = 200" in text
    cell.write_text(text.replace("cell_m = 200", "cell_m = 250"))
    assert cm.cached_map(airport_file, DEFAULT_PATTERN_RULES, cell, tmp_path) != first and len(builds) == 2
    moved = dataclasses.replace(airport, runways=(dataclasses.replace(airport.runways[0],
                                threshold=airport.runways[0].threshold + 1.0),) + airport.runways[1:])
    rules = PatternRules.load()
    assert cm.content_key(moved, rules, params.costmap) != cm.content_key(airport, rules, params.costmap)


def test_a_cache_that_cannot_be_written_still_gives_the_map(costmap, airport, params, tmp_path, monkeypatch, caplog):
    from companion.app import costmap_cache as cm
    monkeypatch.setattr(CostMap, "build", staticmethod(lambda *a, **k: costmap))
    blocked = tmp_path / "file-not-folder"
    blocked.write_text("")
    got = cm.cached_costmap(airport, PatternRules.load(), params.costmap, blocked / "cache")
    assert got is costmap and "cannot be kept" in caplog.text


def test_the_cache_key_covers_every_module_the_build_imports():
    """A cached map is rebuilt when any module it was built with changes: the
    build's own module and, transitively, every module of the package it
    imports at module level (the paths are flown with the route follower and
    the turn model)."""
    import ast
    import inspect
    from pathlib import Path

    from companion.app import costmap_cache as cm
    built_in = Path(inspect.getfile(CostMap))       # companion/sorts/costmap.py
    root = built_in.parent.parent                   # companion/

    def imports(path: Path) -> set[Path]:
        out = set()
        for node in ast.parse(path.read_text()).body:   # module level only
            if isinstance(node, ast.ImportFrom) and node.level:
                base = path.parent
                for _ in range(node.level - 1):
                    base = base.parent
                names = [node.module] if node.module else [a.name for a in node.names]
                for name in names:
                    target = base.joinpath(*name.split("."))
                    for f in (target.with_suffix(".py"), target / "__init__.py"):
                        if f.is_file():
                            out.add(f.resolve())
        return out

    seen, todo = set(), [built_in.resolve()]
    while todo:
        f = todo.pop()
        if f in seen:
            continue
        seen.add(f)
        todo.extend(imports(f))
    seen = {f for f in seen if f.name != "__init__.py"}
    assert seen <= {Path(p).resolve() for p in cm._BUILT_BY}, sorted(str(f.relative_to(root)) for f in seen)
