"""The reachability service without ROS: loads a robot and a world, builds or loads the graph, answers queries.

service_node.py wraps this class in rclpy services; the planner uses it in-process through the same methods.
Every public method either returns an answer or raises an RlgpError whose message says what was wrong; a failed
call leaves the graph and the library as they were.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike

from rlgp_core.errors import ConfigError, QueryError, RlgpError
from rlgp_core.input_files import inside_directories, shown_path
from rlgp_core.robot_model import RobotConfig, RobotModel
from rlgp_core.world import World, load_world

from .graph_store import load_or_build, remove_orphan_temporaries
from .ik import IkParams
from .reachability_graph import GraphParams, GraphStats, ReachabilityGraph
from .robot_geometry import RobotGraphGeometry
from .solution_library import PathResult

GRAPH_FORMAT_TAG = "rlgp-graph-v1"


@dataclass(frozen=True)
class LoadReport:
    world: str
    num_nodes: int
    build_time: float
    from_cache: bool
    cache_file: str
    message: str


@dataclass(frozen=True)
class PairAnswer:
    cost: float  # math.inf when the pair failed
    from_library: bool
    failure: str | None = None  # why the pair has no path; None when it has one

    @property
    def ok(self) -> bool:
        return self.failure is None


@dataclass(frozen=True)
class ServiceStats:
    robot: str
    world: str  # "" before a world is loaded
    cache_file: Path | None  # None: the graph is not persisted
    graph: GraphStats


@dataclass
class ServiceSettings:
    robot_config: Path
    world_file: Path | None = None
    cache_dir: Path | None = None  # None: no persistence
    graph: GraphParams = field(default_factory=GraphParams)
    ik: IkParams = field(default_factory=IkParams)
    padding: float = 0.0
    world_dirs: tuple[Path, ...] | None = None  # load_world reads only below these; None: anywhere
    build_timeout: float = math.inf  # s a graph build may take before it is given up


class BuildStopped(ConfigError):
    """A graph build passed its deadline or was stopped for a shutdown."""


class ReachabilityService:
    def __init__(
        self, settings: ServiceSettings, log: Callable[[str], None] = print, warn: Callable[[str], None] | None = None
    ):
        settings.graph.validate()
        settings.ik.validate()
        if not (isinstance(settings.build_timeout, (int, float)) and settings.build_timeout > 0):  # NaN fails too
            raise ConfigError(f"build_timeout must be a positive number of seconds; got {settings.build_timeout!r}")
        self.settings = settings
        self.log = log
        self.warn = warn or log
        self.robot = RobotModel(RobotConfig.from_yaml(settings.robot_config))
        self._lock = threading.RLock()
        self._loading = threading.Lock()
        self._stopping = threading.Event()
        self.cache_dir = self._usable_cache_dir(settings.cache_dir)
        self.world: World | None = None
        self.graph: ReachabilityGraph | None = None
        self.geometry: RobotGraphGeometry | None = None
        self.cache_file: Path | None = None
        self.last_path: PathResult | None = None
        if settings.world_file is not None:
            self.load_world(settings.world_file)

    # ----- world and graph ---------------------------------------------------------------------------------
    def fingerprint(self, world: World) -> str:
        """Identity of (robot, world, parameters): a cached graph is only reused when all three match."""
        content = {
            "format": GRAPH_FORMAT_TAG,
            "robot_urdf": hashlib.sha256(self.robot.urdf_text.encode()).hexdigest(),
            "robot_joints": list(self.robot.joint_names),
            "world": world.fingerprint(),
            # the file alone does not pin the geometry: how a table or cabinet is built from it may change
            "world_geometry": _geometry_digest(world),
            "graph": asdict(self.settings.graph),
            "ik": asdict(self.settings.ik),
            "padding": self.settings.padding,
        }
        return hashlib.sha256(json.dumps(content, sort_keys=True).encode()).hexdigest()

    def _usable_cache_dir(self, cache_dir: Path | None) -> Path | None:
        """cache_dir created if need be, cleared of temporaries a killed save left; None (and a warning) when it
        cannot be created: the service then serves without persistence rather than not at all."""
        if cache_dir is None:
            return None
        try:
            cache_dir.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            self.warn(
                f"cache_dir {shown_path(cache_dir)} cannot be created ({error.strerror}); serving without "
                "persistence: graphs are built at every load and not saved"
            )
            return None
        removed = remove_orphan_temporaries(cache_dir)
        if removed:
            self.log(f"removed {len(removed)} temporary file(s) an interrupted save left in {cache_dir}")
        if not os.access(cache_dir, os.W_OK):
            self.warn(f"cache_dir {cache_dir} is not writable; stored graphs are read from it, new ones not saved")
        return cache_dir

    def stop(self) -> None:
        """Ends a running graph build (it fails with a message) and refuses new ones: the node is shutting down."""
        self._stopping.set()

    def _build_guard(self, world: World) -> Callable[[], None]:
        deadline = time.monotonic() + self.settings.build_timeout

        def check() -> None:
            if self._stopping.is_set():
                raise BuildStopped(f"graph build for world '{world.name}' stopped: the service is shutting down")
            if time.monotonic() > deadline:
                raise BuildStopped(
                    f"graph build for world '{world.name}' passed its deadline (build_timeout "
                    f"{self.settings.build_timeout:g} s) before n_nodes={self.settings.graph.n_nodes} samples "
                    "validated: the sampling regions may be mostly unreachable or blocked; enlarge them, lower "
                    "n_nodes or raise build_timeout"
                )

        return check

    def load_world(self, world_file: str | Path, rebuild: bool = False) -> LoadReport:
        """Loads a world and builds its graph (or loads it from the cache). On error the old world stays.

        One load at a time: a second one while a build runs is refused at once rather than queued, so loads never
        hold more than one of the threads that answer queries."""
        if not self._loading.acquire(blocking=False):
            raise QueryError(
                f"world {shown_path(world_file)} not loaded: another world is being loaded; try again when it is done"
            )
        try:
            return self._load_world(world_file, rebuild)
        finally:
            self._loading.release()

    def _load_world(self, world_file: str | Path, rebuild: bool) -> LoadReport:
        if self.settings.world_dirs is not None:
            world_file = inside_directories(world_file, self.settings.world_dirs, "world file")
        world = load_world(world_file)
        geometry = RobotGraphGeometry(
            self.robot, world, self.settings.ik, self.settings.padding, before_sample=self._build_guard(world)
        )
        fingerprint = self.fingerprint(world)
        cache_file = None
        started = time.perf_counter()
        if self.cache_dir is not None:
            cache_file = self.cache_dir / f"{self.robot.config.name}-{world.name}-{fingerprint[:16]}.npz"
            if rebuild and cache_file.exists():
                cache_file.unlink()
            graph, from_cache, message = load_or_build(
                cache_file, geometry, self.settings.graph, fingerprint, self.log, self.warn
            )
        else:
            graph = ReachabilityGraph(geometry, self.settings.graph)
            graph.build()
            from_cache, message = False, "built (no cache directory in use)"
        elapsed = time.perf_counter() - started
        with self._lock:
            self.world, self.geometry, self.graph, self.cache_file = world, geometry, graph, cache_file
            self.last_path = None
        stats = graph.stats()
        report = LoadReport(
            world.name,
            stats.nodes,
            stats.build.build_time_s if not from_cache else elapsed,
            from_cache,
            str(cache_file or ""),
            message,
        )
        self.log(
            f"world '{world.name}': {stats.nodes} nodes, {stats.edges} edges, "
            f"{'loaded from cache' if from_cache else 'built'} in {report.build_time:.2f} s ({message})"
        )
        return report

    def _require_graph(self) -> ReachabilityGraph:
        if self.graph is None:
            raise QueryError("no world is loaded: call load_world (service ~/load_world) first")
        return self.graph

    def save(self) -> None:
        """Persists the graph with everything the queries added (enhanced nodes, removed edges, library)."""
        from .graph_store import save

        with self._lock:
            if self.graph is not None and self.cache_file is not None and self.world is not None:
                try:
                    save(self.cache_file, self.graph, self.fingerprint(self.world))
                except OSError as error:
                    self.warn(
                        f"could not save the graph to {self.cache_file} ({error.strerror}); what the queries "
                        "added since the load is lost"
                    )

    # ----- queries -----------------------------------------------------------------------------------------
    def path(self, start: ArrayLike, goal: ArrayLike) -> PathResult:
        graph = self._require_graph()
        result = graph.query(np.asarray(start, float), np.asarray(goal, float))
        self.last_path = result
        return result

    def heuristic_cost(self, start: ArrayLike, goal: ArrayLike) -> PairAnswer:
        try:
            result = self.path(start, goal)
        except QueryError as error:
            return PairAnswer(math.inf, False, str(error))
        return PairAnswer(result.cost, result.from_library)

    def heuristic_costs(self, pairs: Sequence[tuple[ArrayLike, ArrayLike]]) -> list[PairAnswer]:
        return [self.heuristic_cost(start, goal) for start, goal in pairs]

    def stats(self) -> ServiceStats:
        graph = self._require_graph()
        return ServiceStats(
            self.robot.config.name, self.world.name if self.world else "", self.cache_file, graph.stats()
        )


def _geometry_digest(world: World) -> str:
    digest = hashlib.sha256()
    for item in world.collision_geometries(include_objects=False):
        digest.update(item.name.encode())
        digest.update(np.round(np.asarray(item.X_WG, float), 6).tobytes())
        digest.update(np.round(np.asarray(item.primitive.size, float), 6).tobytes())
    return digest.hexdigest()


def settings_from_parameters(
    robot_config: str,
    world_file: str,
    cache_dir: str,
    graph: dict,
    ik: dict | None = None,
    padding: float = 0.0,
    world_dirs: Sequence[str] | None = None,
    build_timeout: float = math.inf,
) -> ServiceSettings:
    """Settings from plain values (ROS parameters, CLI flags); unknown or bad graph parameters raise ConfigError.

    world_dirs (None: anywhere) gets the start-up world's directory added: the operator named it."""
    graph_params = GraphParams.from_mapping(graph, "reachability parameters")
    try:
        ik_params = IkParams(**(ik or {}))
    except TypeError as exc:
        raise ConfigError(f"IK parameters: {exc}") from exc
    if world_dirs is not None and world_file:
        world_dirs = [*world_dirs, str(Path(world_file).parent)]
    return ServiceSettings(
        Path(robot_config),
        Path(world_file) if world_file else None,
        Path(cache_dir) if cache_dir else None,
        graph_params,
        ik_params,
        padding,
        tuple(Path(d) for d in world_dirs) if world_dirs is not None else None,
        build_timeout,
    )


__all__ = [
    "ReachabilityService",
    "ServiceSettings",
    "ServiceStats",
    "LoadReport",
    "PairAnswer",
    "settings_from_parameters",
    "RlgpError",
]
