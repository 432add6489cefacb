"""Persistence of a reachability graph and its solution library, without pickle.

One .npz file (numpy arrays only, read with allow_pickle=False) per (robot, world, parameters)
fingerprint. Its `metadata` member is a JSON blob: format version, fingerprint, parameters,
counts and the sha256 of the array payload, so a truncated or corrupted file, an old format or
a graph built for another robot/world is detected and rebuilt, never used. Files are written
atomically: a temporary file in the same directory, fsync, os.replace, fsync of the directory.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import time
import zipfile
from pathlib import Path
from typing import Any, Callable

import numpy as np

from rlgp_core.errors import RlgpError

from .reachability_graph import BuildReport, GraphGeometry, GraphParams, GraphState, ReachabilityGraph, params_as_dict
from .solution_library import PathResult, SolutionKey

FORMAT_VERSION = 1
_METADATA = "metadata"
_NODE_AND_EDGE_ARRAYS = (
    "points",
    "configurations",
    "node_costs",
    "alive",
    "edge_pairs",
    "edge_costs",
    "edge_checked",
    "removed_pairs",
)
_LIBRARY_ARRAYS = (
    "library_keys",
    "library_costs",
    "library_offsets",
    "library_configurations",
    "library_points",
    "library_node_ids",
)
# What a damaged file can raise while numpy/zipfile/json read it.
_READ_ERRORS = (OSError, EOFError, ValueError, KeyError, IndexError, TypeError, zipfile.BadZipFile, UnicodeDecodeError)


class GraphStoreError(RlgpError):
    """A stored graph is missing, corrupt, of another format version, or built for another setup."""


def graph_fingerprint(params: GraphParams, *descriptions: str) -> str:
    """sha256 identifying a (robot, world, parameters) setup, e.g. descriptions = (URDF text, world YAML text)."""
    digest = hashlib.sha256()
    digest.update(json.dumps(params_as_dict(params), sort_keys=True).encode())
    for text in descriptions:
        encoded = text.encode()
        digest.update(len(encoded).to_bytes(8, "little"))  # length prefix: ("ab", "c") != ("a", "bc")
        digest.update(encoded)
    return digest.hexdigest()


def _payload_sha256(arrays: dict[str, np.ndarray]) -> str:
    digest = hashlib.sha256()
    for name in sorted(arrays):
        array = np.ascontiguousarray(arrays[name])
        digest.update(f"{name}|{array.dtype.str}|{array.shape}|".encode())
        digest.update(array.tobytes())
    return digest.hexdigest()


def _library_arrays(library: list[tuple[SolutionKey, PathResult]], nq: int) -> dict[str, np.ndarray]:
    lengths = [len(path.node_ids) for _, path in library]
    return {
        "library_keys": np.array([key[0] + key[1] for key, _ in library], dtype=np.int64).reshape(-1, 6),
        "library_costs": np.array([path.cost for _, path in library], dtype=float),
        "library_offsets": np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64),
        "library_configurations": (
            np.concatenate([path.configurations for _, path in library]) if library else np.empty((0, nq))
        ),
        "library_points": np.concatenate([path.points for _, path in library]) if library else np.empty((0, 3)),
        "library_node_ids": np.array([i for _, path in library for i in path.node_ids], dtype=np.int64),
    }


def _library_entries(arrays: dict[str, np.ndarray]) -> list[tuple[SolutionKey, PathResult]]:
    keys, costs, offsets = arrays["library_keys"], arrays["library_costs"], arrays["library_offsets"]
    if (
        keys.ndim != 2
        or keys.shape[1] != 6
        or costs.shape != (len(keys),)
        or offsets.shape != (len(keys) + 1,)
        or offsets[0] != 0
        or np.any(np.diff(offsets) < 1)
        or offsets[-1] != len(arrays["library_node_ids"])
    ):
        raise ValueError("library arrays are inconsistent (keys, costs and offsets disagree)")
    entries = []
    for row, cost, begin, end in zip(keys.tolist(), costs, offsets[:-1], offsets[1:]):
        key: SolutionKey = (tuple(row[:3]), tuple(row[3:]))
        entries.append(
            (
                key,
                PathResult(
                    float(cost),
                    arrays["library_configurations"][begin:end],
                    tuple(arrays["library_node_ids"][begin:end].tolist()),
                    arrays["library_points"][begin:end],
                ),
            )
        )
    return entries


def save(path: str | os.PathLike[str], graph: ReachabilityGraph, fingerprint: str) -> None:
    """Write graph and library to path atomically (an existing file is replaced only by a complete one)."""
    path = Path(path)
    state = graph.export_state()
    arrays = {name: getattr(state, name) for name in _NODE_AND_EDGE_ARRAYS}
    arrays.update(_library_arrays(state.library, state.configurations.shape[1]))
    metadata = {
        "format_version": FORMAT_VERSION,
        "fingerprint": fingerprint,
        "params": params_as_dict(graph.params),
        "counts": {
            "nodes": int(state.alive.sum()),
            "node_slots": len(state.alive),
            "edges": len(state.edge_pairs),
            "removed_edges": len(state.removed_pairs),
            "library_entries": len(state.library),
        },
        "payload_sha256": _payload_sha256(arrays),
        "enhanced_nodes": state.enhanced_nodes,
        "replaced_nodes": state.replaced_nodes,
        "dropped_nodes": state.dropped_nodes,
        "build": {
            "build_time_s": state.build.build_time_s,
            "attempts": state.build.attempts,
            "rejections": state.build.rejections,
        },
        "rng_state": state.rng_state,
        "saved_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    blob = np.frombuffer(json.dumps(metadata, sort_keys=True).encode(), dtype=np.uint8)
    path.parent.mkdir(parents=True, exist_ok=True)
    descriptor, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(descriptor, "wb") as stream:
            # numpy's stub: mypy matches the ** entries against savez's allow_pickle: bool as well
            np.savez(stream, **{_METADATA: blob}, **arrays)  # type: ignore[arg-type]
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(temporary, path)
    except BaseException:
        if os.path.exists(temporary):
            os.unlink(temporary)
        raise
    directory = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(directory)  # make the rename itself durable
    finally:
        os.close(directory)


def load(
    path: str | os.PathLike[str], geometry: GraphGeometry, params: GraphParams, expected_fingerprint: str
) -> ReachabilityGraph:
    """The graph stored at path; GraphStoreError if it is missing, corrupt, of another version or setup."""
    path = Path(path)
    if not path.is_file():
        raise GraphStoreError(f"no graph file at {path}")
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {name: npz[name] for name in npz.files}
        metadata: dict[str, Any] = json.loads(arrays.pop(_METADATA).tobytes().decode())
        version = metadata["format_version"]
    except _READ_ERRORS as exc:
        raise GraphStoreError(f"{path}: truncated or corrupt graph file ({type(exc).__name__}: {exc})") from exc
    if version != FORMAT_VERSION:
        raise GraphStoreError(
            f"{path}: graph file format version {version!r}; this code reads version {FORMAT_VERSION} only"
        )
    missing = sorted(set(_NODE_AND_EDGE_ARRAYS + _LIBRARY_ARRAYS) - set(arrays))
    if missing or metadata.get("payload_sha256") != _payload_sha256(arrays):
        what = f"arrays {missing} missing" if missing else "array payload does not match its sha256 checksum"
        raise GraphStoreError(f"{path}: truncated or corrupt graph file ({what})")
    if metadata.get("fingerprint") != expected_fingerprint:
        raise GraphStoreError(
            f"{path}: graph was built for another robot, world or parameters (fingerprint "
            f"{metadata.get('fingerprint')!r}, expected {expected_fingerprint!r})"
        )
    stored_params, wanted_params = metadata.get("params", {}), params_as_dict(params)
    differing = sorted(
        k for k in set(stored_params) | set(wanted_params) if stored_params.get(k) != wanted_params.get(k)
    )
    if differing:
        raise GraphStoreError(
            f"{path}: graph was built with other parameters: "
            + ", ".join(f"{k} stored {stored_params.get(k)!r}, requested {wanted_params.get(k)!r}" for k in differing)
        )
    try:
        build = metadata["build"]
        state = GraphState(
            **{name: arrays[name] for name in _NODE_AND_EDGE_ARRAYS},
            enhanced_nodes=int(metadata["enhanced_nodes"]),
            replaced_nodes=int(metadata["replaced_nodes"]),
            dropped_nodes=int(metadata["dropped_nodes"]),
            build=BuildReport(float(build["build_time_s"]), int(build["attempts"]), dict(build["rejections"])),
            rng_state=metadata["rng_state"],
            library=_library_entries(arrays),
        )
        return ReachabilityGraph.from_state(geometry, params, state)
    except _READ_ERRORS as exc:
        raise GraphStoreError(f"{path}: inconsistent graph file ({type(exc).__name__}: {exc})") from exc


def load_or_build(
    path: str | os.PathLike[str],
    geometry: GraphGeometry,
    params: GraphParams,
    fingerprint: str,
    log: Callable[[str], None],
    warn: Callable[[str], None] | None = None,
) -> tuple[ReachabilityGraph, bool, str]:
    """(graph, from_cache, message): the stored graph if valid, else a freshly built one, saved to path.

    A missing, corrupt or mismatched file is reported through log and replaced, never used.
    A failure to save the new graph is reported through warn (default: log); the built graph is returned anyway.
    """
    try:
        graph = load(path, geometry, params, fingerprint)
    except GraphStoreError as exc:
        reason = str(exc)
    else:
        stats = graph.stats()
        message = (
            f"loaded reachability graph from {path}: {stats.nodes} nodes, {stats.edges} edges, "
            f"{stats.library_size} library entries"
        )
        log(message)
        return graph, True, message
    graph = ReachabilityGraph(geometry, params)
    report = graph.build()
    built = f"{reason}; built a new graph ({params.n_nodes} nodes in {report.build_time_s:.2f} s)"
    try:
        save(path, graph, fingerprint)
    except OSError as exc:
        message = f"{built} and could not save it to {path} ({exc.strerror})"
        # a call site of its own: rclpy refuses one call site logging at two severities
        (warn or log)(message)
    else:
        message = f"{built} and saved it to {path}"
        log(message)
    return graph, False, message


ORPHAN_AGE = 60.0  # s since a temporary was last written: a save takes well under a second, so older ones are orphans


def remove_orphan_temporaries(directory: str | os.PathLike[str]) -> list[Path]:
    """Removes the temporaries of saves that were killed before their rename (`.<name>.npz.<random>.tmp`), left
    alone for ORPHAN_AGE s: another process sharing the directory may be writing one. Returns what was removed."""
    removed = []
    now = time.time()
    for temporary in Path(directory).glob(".*.npz.*.tmp"):
        try:
            if now - temporary.stat().st_mtime > ORPHAN_AGE:
                temporary.unlink()
                removed.append(temporary)
        except OSError:
            continue  # gone already, or a read-only directory: nothing to clean there
    return removed
