"""The three driving scenarios: road maps in this package, SMARTS scenarios built on first use.

Each scenario is a SUMO road network written as plain node/edge files (``maps/<name>/``,
turned into ``map.net.xml`` by SUMO's ``netconvert``) plus a SMARTS scenario-studio definition
(ego mission and traffic) written below. Building one takes about 2 s and happens once per
set of traffic parameters: the result lives in a cache folder named after a hash of the map
files and the parameters (:func:`scenario_dir`), guarded by a file lock so that parallel envs
build it once.

======================= ================ =====================================================
scenario                map              ego mission, traffic
======================= ================ =====================================================
``overtaking``          one-way road,    from lane 0 (right), 20 m, to the road's end in lane
                        300 m, 2 lanes   0; a slow leader (``leader_speed`` m/s) 30 m ahead in
                                         lane 0; a flow of ``traffic_rate`` veh/h in lane 1
``intersection``        4-way junction,  from the south arm, 40 m before the junction, left
                        1 lane each way  turn to 60 m down the west arm; flows of
                                         ``traffic_rate`` veh/h west→east, east→west (the
                                         priority road) and north→south (oncoming)
``tjunction``           T-junction,      from the side road (south), left turn onto the main
                        1 lane each way  road westwards (60 m); flows of ``traffic_rate``
                                         veh/h west→east and east→west (priority road)
======================= ================ =====================================================

Speed limit 13.89 m/s (50 km/h) everywhere. Traffic is simulated by SUMO, with its own seed
drawn at every reset (so episodes differ); it starts at time 0 on an empty map and the ego
(and the overtaking leader) enter at ``EGO_START_S`` = 10 s, when the streams are running.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import logging
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = [
    "DRIVING_EXTRA",
    "SCENARIOS",
    "DrivingScenario",
    "build_scenario",
    "require_smarts",
    "scenario_dir",
    "traffic_params",
]

log = logging.getLogger(__name__)

DRIVING_EXTRA = "coxq-torchrl[driving]"
MAPS = Path(__file__).parent / "maps"
# Bump when the scenario definitions below change, so that old caches are not reused.
BUILD_VERSION = 3
# The ego enters this many seconds after the traffic starts, so that the streams have reached
# the junction (or the overtaking lane is busy) when it arrives; SMARTS's reset simulates this
# lead-in (about 100 SUMO steps) before the first observation.
EGO_START_S = 10.0


def require_smarts() -> None:
    """Raise an ``ImportError`` naming the extra to install when SMARTS or SUMO is missing.

    Examples:
        >>> try:
        ...     require_smarts()
        ... except ImportError as err:
        ...     assert "coxq-torchrl[driving]" in str(err)
    """
    import importlib.util

    missing = [m for m in ("smarts", "sumo", "pybullet") if importlib.util.find_spec(m) is None]
    if missing:
        raise ImportError(
            f"the driving tasks need SMARTS with SUMO (missing: {', '.join(missing)}). "
            f"Install the optional extra: pip install '{DRIVING_EXTRA}'."
        )


@dataclass(frozen=True)
class DrivingScenario:
    """One scenario: its map folder and the defaults of its traffic parameters."""

    name: str
    defaults: dict[str, float]


# Default densities: with them the scripted route follower (which yields to nobody) collided in
# 4/10 (intersection at 800 veh/h) and 7/10 (T-junction at 1200 veh/h) episodes and in 0/10 at
# 500 veh/h (T-junction), so the defaults sit in between: the left turns need gap acceptance.
SCENARIOS: dict[str, DrivingScenario] = {
    s.name: s
    for s in (
        DrivingScenario("overtaking", {"traffic_rate": 600.0, "leader_speed": 4.0}),
        DrivingScenario("intersection", {"traffic_rate": 700.0}),
        DrivingScenario("tjunction", {"traffic_rate": 1000.0}),
    )
}


def traffic_params(name: str, **overrides: Any) -> dict[str, float]:
    """The scenario's traffic parameters with ``overrides`` applied and checked.

    ``traffic_rate`` (vehicles per hour per stream) must be in ``[0, 3600]`` (0 = no traffic
    but the overtaking leader); ``leader_speed`` (m/s, overtaking only) in ``[0.5, 13.89]``.

    Examples:
        >>> traffic_params("tjunction", traffic_rate=0)
        {'traffic_rate': 0.0}
    """
    if name not in SCENARIOS:
        raise ValueError(f"scenario must be one of {sorted(SCENARIOS)}, got {name!r}.")
    params = dict(SCENARIOS[name].defaults)
    unknown = sorted(set(overrides) - set(params))
    if unknown:
        raise ValueError(
            f"unknown traffic parameter(s) {unknown} for scenario {name!r}; "
            f"allowed: {sorted(params)}."
        )
    ranges = {"traffic_rate": (0.0, 3600.0), "leader_speed": (0.5, 13.89)}
    for key, value in overrides.items():
        lo, hi = ranges[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not lo <= value <= hi:
            raise ValueError(f"{key} must be a number in [{lo}, {hi}], got {value!r}.")
        params[key] = float(value)
    return params


def _cache_root() -> Path:
    root = os.environ.get("COXQ_DRIVING_CACHE")
    if root:
        return Path(root)
    return (
        Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "coxq-torchrl" / "smarts"
    )


def scenario_dir(name: str, params: dict[str, float], cache_root: str | Path | None = None) -> Path:
    """Where the built scenario for ``(name, params)`` lives (built or not).

    The folder name hashes the map files, the parameters and :data:`BUILD_VERSION`. The cache
    root is ``cache_root``, else ``$COXQ_DRIVING_CACHE``, else
    ``$XDG_CACHE_HOME/coxq-torchrl/smarts`` (``~/.cache/...``).
    """
    digest = hashlib.sha256()
    digest.update(json.dumps([name, sorted(params.items()), BUILD_VERSION]).encode())
    for path in sorted((MAPS / name).glob("*.xml")):
        digest.update(path.read_bytes())
    root = Path(cache_root) if cache_root is not None else _cache_root()
    return root / f"{name}-{digest.hexdigest()[:12]}"


def build_scenario(
    name: str, params: dict[str, float], cache_root: str | Path | None = None
) -> Path:
    """The built scenario folder for ``(name, params)``, building it first if needed.

    The build (``netconvert`` then SMARTS's ``gen_scenario``) runs in a subprocess whose
    ``HOME`` is a temporary folder, so SMARTS's build logs (``~/.smarts``) and its global seeding
    do not touch this process or the user's home. A lock file serialises concurrent builds.
    """
    require_smarts()
    target = scenario_dir(name, params, cache_root)
    done = target / ".built"
    if done.exists():
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    with open(target.with_suffix(".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            if done.exists():  # another process built it while we waited
                return target
            log.info("building SMARTS scenario %s %s into %s", name, params, target)
            staging = Path(tempfile.mkdtemp(prefix=f".{name}-", dir=target.parent))
            try:
                env = {**os.environ, "HOME": str(staging / "_home")}
                cmd = [
                    sys.executable,
                    "-m",
                    __name__,
                    name,
                    json.dumps(params),
                    str(staging),
                    str(target),
                ]
                result = subprocess.run(cmd, env=env, capture_output=True, text=True)
                if result.returncode != 0:
                    raise RuntimeError(
                        f"building driving scenario {name!r} failed:\n{result.stderr[-3000:]}"
                    )
                shutil.rmtree(staging / "_home", ignore_errors=True)
                (staging / ".built").touch()
                if target.exists():
                    shutil.rmtree(target)
                staging.rename(target)
            finally:
                shutil.rmtree(staging, ignore_errors=True)
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
    return target


# ---------------------------------------------------------------- scenario definitions
def _netconvert(name: str, out: Path) -> None:
    import sumo

    exe = Path(sumo.SUMO_HOME) / "bin" / "netconvert"
    subprocess.run(
        [
            str(exe),
            f"--node-files={MAPS / name / 'map.nod.xml'}",
            f"--edge-files={MAPS / name / 'map.edg.xml'}",
            f"--output-file={out / 'map.net.xml'}",
            "--no-turnarounds=true",
            # Keep the coordinates of the node files (the scenario definitions use them).
            "--offset.disable-normalization=true",
        ],
        check=True,
        capture_output=True,
    )


def _definition(name: str, params: dict[str, float]):
    from smarts.sstudio import sstypes as t

    def car(tag: str, **kw):
        return t.TrafficActor(name=tag, **kw)

    def flow(begin: tuple, end: tuple, tag: str):
        return t.Flow(
            route=t.Route(begin=begin, end=end),
            rate=params["traffic_rate"],
            actors={car(tag): 1.0},
            randomly_spaced=True,
        )

    flows, trips = [], []
    if name == "overtaking":
        mission = t.Mission(
            t.Route(begin=("road", 0, 20), end=("road", 0, 290)), start_time=EGO_START_S
        )
        leader = car(
            "leader",
            max_speed=params["leader_speed"],
            speed=t.Distribution(mean=1.0, sigma=0.0),
            depart_speed=params["leader_speed"],
        )
        trips.append(
            t.Trip(
                vehicle_name="leader",
                route=t.Route(begin=("road", 0, 50), end=("road", 0, "max")),
                depart=EGO_START_S,  # 30 m ahead of the ego when it enters
                actor=leader,
            )
        )
        if params["traffic_rate"] > 0:
            flows.append(flow(("road", 1, 0), ("road", 1, "max"), "passing"))
    else:
        mission = t.Mission(
            t.Route(begin=("south-in", 0, 60), end=("west-out", 0, 60)), start_time=EGO_START_S
        )
        if params["traffic_rate"] > 0:
            flows.append(flow(("west-in", 0, 0), ("east-out", 0, "max"), "eastbound"))
            flows.append(flow(("east-in", 0, 0), ("west-out", 0, "max"), "westbound"))
            if name == "intersection":
                flows.append(flow(("north-in", 0, 0), ("south-out", 0, "max"), "oncoming"))
    # SUMO's duarouter fails on an empty route file: no traffic at all is no Traffic entry.
    traffic = {"traffic": t.Traffic(flows=flows, trips=trips or None)} if flows or trips else None
    # No map_spec: SMARTS then finds map.net.xml in the scenario folder itself, so the built
    # folder holds no absolute path and can be moved from the staging folder into the cache.
    return t.Scenario(traffic=traffic, ego_missions=[mission])


def _build_here(name: str, params: dict[str, float], out: Path, final: Path) -> None:
    import cloudpickle
    from smarts.sstudio import sstypes
    from smarts.sstudio.genscenario import gen_scenario

    out.mkdir(parents=True, exist_ok=True)
    _netconvert(name, out)
    gen_scenario(_definition(name, params), output_dir=str(out))
    # A map spec pointing at the final folder, with the spacing SMARTS uses at run time: every
    # SMARTS call that loads this scenario's map then finds the same spec, so the road network
    # (whose loading also starts a checking subprocess, ~5 s here) is built once per env, not
    # three times.
    spec = sstypes.MapSpec(source=str(final), lanepoint_spacing=1.0)
    (out / "build" / "map").mkdir(parents=True, exist_ok=True)
    with open(out / "build" / "map" / "map_spec.pkl", "wb") as f:
        cloudpickle.dump(spec, f)


if __name__ == "__main__":  # the build subprocess of build_scenario
    _build_here(sys.argv[1], json.loads(sys.argv[2]), Path(sys.argv[3]), Path(sys.argv[4]))
