"""A self-play run's folder as it fills: episodes written as they finish,
so a run that is stopped loses nothing, and `--resume` carries on from the
episodes already there.

`run.json` names what the episodes depend on (planner, agents, seed, world,
the digests of every input file and of the code, the versions of the
numerical packages: the same code flew the demo differently on two installs
a numpy, torch or JSBSim release apart). A resumed run must match
it in every field, or the folder would hold two different experiments under
one summary. `episodes.jsonl` holds one finished episode a line; a last line
cut short by a kill is dropped and that episode is flown again.
"""
from __future__ import annotations

import gzip
import hashlib
import json
import logging
import shutil
from pathlib import Path

from ..errors import SitlError

log = logging.getLogger("sitl")

MANIFEST = "run.json"
EPISODES = "episodes.jsonl"
SUMMARY = "summary.json"
ARCHIVE = "episodes.jsonl.gz"      # an archived run's episodes, without their bulky series
# per agent: the flown track, the reference and every decision's latency (the summary keeps the
# latency percentiles); what an archive leaves out
BULKY = ("track", "reference", "decision_ms")
_CODE_PACKAGES = ("companion", "sitl")
# the packages whose arithmetic the flights depend on
_NUMERICAL_PACKAGES = ("numpy", "torch", "jsbsim", "pymavlink")


class RunFolderError(SitlError, ValueError):
    """A run folder that cannot be resumed: says which file and what is wrong."""


def file_digest(path: Path | None) -> str | None:
    if path is None:
        return None
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


def code_digest() -> str:
    """The planners' and simulator's source, so a run is never resumed
    across a change of the code that flies it."""
    h = hashlib.sha256()
    for package in _CODE_PACKAGES:
        root = Path(__import__(package).__file__).parent
        for f in sorted(root.rglob("*.py")):
            h.update(str(f.relative_to(root.parent)).encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


def runtime_versions() -> dict:
    """Python's and the numerical packages' versions, as installed."""
    import platform
    from importlib.metadata import PackageNotFoundError, version
    out = {"python": platform.python_version()}
    for name in _NUMERICAL_PACKAGES:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    return out


class RunFolder:
    """Episodes of one run (one planner, one agent count) on disk."""

    def __init__(self, out: Path, manifest: dict):
        self.out = Path(out)
        self.manifest = dict(manifest)
        self.elapsed_before_s = 0.0
        self.done: dict[int, dict] = {}
        self._fh = None

    # -- starting -----------------------------------------------------------------
    def start(self, resume: bool, episodes: int) -> dict[int, dict]:
        """Open the folder for writing; with `resume`, first load the finished
        episodes (those below `episodes`) a stopped run of the same
        experiment left. Returns them by episode number."""
        self.out.mkdir(parents=True, exist_ok=True)
        held = self._held()
        if not resume and held:
            raise RunFolderError(f"{self.out} already holds a run ({held}): carry it on with --resume, "
                                 f"or give another --out (nothing was changed)")
        if resume and (self.out / EPISODES).exists():
            self._check_manifest()
            self.done = {e: ep for e, ep in self._read_episodes().items() if e < episodes}
        elif resume:
            log.info("%s: nothing to resume (no %s): starting the run", self.out, EPISODES)
        self._fh = (self.out / EPISODES).open("w")
        for e in sorted(self.done):          # rewritten whole: drops a cut-off last line
            self._fh.write(json.dumps(self.done[e]) + "\n")
        self._fh.flush()
        self._write_manifest(self.elapsed_before_s)
        if self.done:
            print(f"{self.out}: resuming, {len(self.done)} of {episodes} episodes already flown")
        return self.done

    def _held(self) -> str:
        """What a run left in the folder ('' if nothing): never overwritten unasked."""
        path = self.out / EPISODES
        if path.exists() and path.stat().st_size > 0:
            n = sum(1 for line in path.read_bytes().splitlines() if line.strip())
            return f"{n} episode{'s' if n != 1 else ''} in {EPISODES}"
        if (self.out / SUMMARY).exists():
            return SUMMARY
        return ""

    def _check_manifest(self) -> None:
        path = self.out / MANIFEST
        if not path.exists():
            raise RunFolderError(f"{path} is missing: {self.out} was not written by a resumable run; "
                                 f"run without --resume to start it afresh")
        try:
            old = json.loads(path.read_text())
        except json.JSONDecodeError as err:
            raise RunFolderError(f"{path} is not valid JSON ({err}); run without --resume to start afresh") from None
        if not isinstance(old, dict):
            raise RunFolderError(f"{path} holds no run description; run without --resume to start afresh")
        for key, value in self.manifest.items():
            if old.get(key) != value:
                raise RunFolderError(
                    f"--resume: {self.out} holds another experiment ({key} was {old.get(key)!r}, "
                    f"now {value!r}); give another --out, or run without --resume to start afresh")
        self.elapsed_before_s = float(old.get("elapsed_s", 0.0))

    def _read_episodes(self) -> dict[int, dict]:
        path = self.out / EPISODES
        lines = path.read_text().split("\n")
        done: dict[int, dict] = {}
        for k, line in enumerate(lines, start=1):
            if not line.strip():
                continue
            try:
                ep = json.loads(line)
            except json.JSONDecodeError as err:
                if k >= len(lines) - 1:        # the last line: the run was stopped while writing it
                    log.warning("%s: line %d is cut short (the run was stopped while writing it); "
                                "that episode is flown again", path, k)
                    continue
                raise RunFolderError(f"{path}: line {k} is not a JSON episode record; "
                                     f"run without --resume to start afresh") from err
            if not isinstance(ep, dict) or not isinstance(ep.get("episode"), int) or "agents" not in ep:
                raise RunFolderError(f"{path}: line {k} is not an episode record "
                                     f"(no episode number or agents)")
            if ep.get("seed") != self.manifest.get("seed"):
                raise RunFolderError(f"{path}: line {k} is an episode of seed {ep.get('seed')!r}, "
                                     f"not {self.manifest.get('seed')!r}")
            done[ep["episode"]] = ep
        return done

    # -- while running -------------------------------------------------------------
    def add(self, episode: dict, elapsed_s: float) -> None:
        """One finished episode, on disk at once."""
        self._fh.write(json.dumps(episode) + "\n")
        self._fh.flush()
        self._write_manifest(self.elapsed_before_s + elapsed_s)

    def close(self, results: list[dict]) -> None:
        """The run is whole: the episodes file in episode order."""
        self._fh.close()
        tmp = self.out / (EPISODES + ".tmp")     # replaced whole: a kill now still leaves every episode
        with tmp.open("w") as fh:
            for ep in results:
                fh.write(json.dumps(ep) + "\n")
        tmp.replace(self.out / EPISODES)

    def _write_manifest(self, elapsed_s: float) -> None:
        tmp = self.out / (MANIFEST + ".tmp")
        tmp.write_text(json.dumps({**self.manifest, "elapsed_s": round(elapsed_s, 1)}, indent=2) + "\n")
        tmp.replace(self.out / MANIFEST)


def archive_run(folder: Path, into: Path) -> Path:
    """A finished run kept small enough for a repository: `into/<run's name>/`
    with its summary.json and run.json as they are and its episodes,
    without the bulky per-agent series, gzipped (a 100-episode JSBSim row:
    about 20 kB). `sitl table` and `sitl compare` read it as a run."""
    folder, into = Path(folder), Path(into)
    for name in (SUMMARY, MANIFEST, EPISODES):
        if not (folder / name).is_file():
            raise RunFolderError(f"{folder}: no {name}: not a finished self-play run "
                                 f"(a stopped one is finished with --resume)")
    dest = into / folder.name
    if dest.resolve() == folder.resolve():
        raise RunFolderError(f"{folder}: archived into itself; give another --into")
    dest.mkdir(parents=True, exist_ok=True)
    lines = []
    for k, line in enumerate((folder / EPISODES).read_text().splitlines(), start=1):
        if not line.strip():
            continue
        try:
            ep = json.loads(line)
            ep["agents"] = [{key: v for key, v in a.items() if key not in BULKY} for a in ep["agents"]]
        except (json.JSONDecodeError, KeyError, TypeError, AttributeError):
            raise RunFolderError(f"{folder / EPISODES}: line {k} is not an episode record") from None
        lines.append(json.dumps(ep))
    tmp = dest / (ARCHIVE + ".tmp")
    with gzip.open(tmp, "wt") as fh:
        fh.write("\n".join(lines) + "\n")
    tmp.replace(dest / ARCHIVE)
    for name in (SUMMARY, MANIFEST):
        shutil.copyfile(folder / name, dest / name)
    return dest


def read_episode_lines(folder: Path) -> list[str]:
    """A run's episode lines: episodes.jsonl, or an archive's episodes.jsonl.gz."""
    folder = Path(folder)
    if (folder / EPISODES).exists() or not (folder / ARCHIVE).exists():
        return (folder / EPISODES).read_text().splitlines()
    try:
        with gzip.open(folder / ARCHIVE, "rt") as fh:
            return fh.read().splitlines()
    except (OSError, EOFError) as exc:
        raise RunFolderError(f"{folder / ARCHIVE}: not a readable archive ({exc})") from None
