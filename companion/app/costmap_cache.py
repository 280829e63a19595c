"""Built cost maps kept on disk (the app's, not the planner's: the planner
takes a CostMap and reads no files). A map is built once (seconds: ~1,700
reference paths) for what it is built from, the airport's geometry, the
pattern rules, the map's own parameters and the code that builds it, and
loaded from runs/cache after (tens of milliseconds). Keyed on that content,
not on file names: an edit to a planner setting the map does not use, or
the same airport in another file, finds the map already built."""
from __future__ import annotations

import dataclasses
import hashlib
import inspect
import logging
import os
from pathlib import Path

import numpy as np

from ..airspace.airport import Airport, PatternRules, load_airport
from ..sorts import CostMap, CostMapParams, load_planner_params

log = logging.getLogger(__name__)
CACHE = Path("runs") / "cache"      # where built maps are kept
# files whose code decides what the map holds (the build and every module it flies the paths
# with): a cached map is rebuilt when any of them changes
_MAP_CODE = Path(inspect.getfile(CostMap))
_BUILT_BY = (_MAP_CODE,) + tuple(_MAP_CODE.parent.parent / f for f in (
    "airspace/airport.py", "airspace/route.py", "airspace/refpath.py", "kinematics.py", "geo.py", "units.py",
    "types.py", "config.py", "trajair.py", "errors.py"))


def content_key(airport: Airport, rules: PatternRules, params: CostMapParams) -> str:
    """What the map is built from, exactly (floats to the bit), and the code."""
    what = _canonical((dataclasses.replace(airport, source="", name=""), rules, params))
    h = hashlib.sha1(what.encode())
    for f in _BUILT_BY:
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def cached_costmap(airport: Airport, rules: PatternRules, params: CostMapParams,
                   cache: str | Path = CACHE) -> CostMap:
    """The map for these, built once and loaded after. Where the cache cannot
    be written (a read-only folder), the map is built and used all the same."""
    path = _path_for(airport, rules, params, cache)
    if path.is_file():
        return CostMap.load(path, airport, params)
    built = CostMap.build(airport, rules, params)
    try:
        _save(built, path)
    except OSError as exc:
        log.warning("%s: the cost map cannot be kept (%s); it is built again at the next start", path, exc)
    return built


def cached_map(airport_file: str | Path, rules_file: str | Path, params_file: str | Path,
               cache: str | Path = CACHE) -> Path:
    """The file of the map for these files (built if not kept yet), for a
    process that loads it itself (the demo's companion)."""
    airport = load_airport(airport_file)
    return _path(airport, PatternRules.load(rules_file), load_planner_params(params_file).costmap, cache)


def _path(airport: Airport, rules: PatternRules, params: CostMapParams, cache: str | Path) -> Path:
    path = _path_for(airport, rules, params, cache)
    if not path.is_file():
        _save(CostMap.build(airport, rules, params), path)
    return path


def _path_for(airport: Airport, rules: PatternRules, params: CostMapParams, cache: str | Path) -> Path:
    return Path(cache) / f"costmap-{content_key(airport, rules, params)}.npz"


def _save(built: CostMap, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp")
    built.save(tmp)
    os.replace(tmp, path)            # whole or absent, whoever wins: safe with several processes


def _canonical(x) -> str:
    """A text that differs whenever the values do: dataclasses by field,
    arrays and floats in hex."""
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        inner = ",".join(f"{f.name}={_canonical(getattr(x, f.name))}" for f in dataclasses.fields(x))
        return f"{type(x).__name__}({inner})"
    if isinstance(x, np.ndarray):
        return "a[" + ",".join(float(v).hex() for v in x.ravel()) + f"]{x.shape}"
    if isinstance(x, (tuple, list)):
        return "(" + ",".join(_canonical(v) for v in x) + ")"
    if isinstance(x, dict):
        return "{" + ",".join(f"{k!r}:{_canonical(v)}" for k, v in sorted(x.items())) + "}"
    if isinstance(x, float):
        return x.hex()
    if isinstance(x, (int, str, bool, type(None))):
        return repr(x)
    # anything else (a frame object): its attributes
    return f"{type(x).__name__}" + _canonical(dict(vars(x)))
