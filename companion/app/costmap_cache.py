"""Built cost maps kept on disk (the app's, not the planner's: the planner
takes a CostMap and reads no files). A map is built once per set of input
files and the code that builds it, and loaded from runs/cache after."""
from __future__ import annotations

import hashlib
import inspect
import os
from pathlib import Path

from ..airspace.airport import Airport, PatternRules, load_airport
from ..sorts import CostMap, CostMapParams, load_planner_params

CACHE = Path("runs") / "cache"      # where built maps are kept
# files whose code decides what the map holds (the build and every module it flies the paths
# with): a cached map is rebuilt when any of them changes
_MAP_CODE = Path(inspect.getfile(CostMap))
_BUILT_BY = (_MAP_CODE,) + tuple(_MAP_CODE.parent.parent / f for f in (
    "airspace/airport.py", "airspace/route.py", "airspace/refpath.py", "kinematics.py", "geo.py", "units.py",
    "types.py", "config.py", "trajair.py", "errors.py"))


def cached_map(airport_file: str | Path, rules_file: str | Path, params_file: str | Path,
               cache: str | Path = CACHE) -> Path:
    """The cost map for these files, built once (seconds: ~1700 reference
    paths) and kept under `cache`, keyed by the files and the code that
    builds it. Safe with several processes building at once."""
    key = hashlib.sha1(b"".join(Path(p).read_bytes() for p in (airport_file, rules_file, params_file, *_BUILT_BY)))
    path = Path(cache) / f"costmap-{key.hexdigest()[:12]}.npz"
    if not path.is_file():
        airport = load_airport(airport_file)
        built = CostMap.build(airport, PatternRules.load(rules_file), load_planner_params(params_file).costmap)
        tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp")
        built.save(tmp)
        os.replace(tmp, path)            # whole or absent, whoever wins
    return path


def load_cached(airport: Airport, rules_file: str | Path, params_file: str | Path,
                params: CostMapParams) -> CostMap:
    """The map `cached_map` keeps for the airport's file and these files, loaded."""
    return CostMap.load(cached_map(airport.source, rules_file, params_file), airport, params)
