"""Persistence of the reachability graph: non-pickle .npz, checksummed, atomic, fingerprinted."""

from __future__ import annotations

import dataclasses
import json
import struct
import zipfile

import numpy as np
import pytest
from toy_geometry import table_world

from rlgp_reachability_srv import graph_store
from rlgp_reachability_srv.graph_store import GraphStoreError, graph_fingerprint, load, load_or_build, save
from rlgp_reachability_srv.reachability_graph import GraphParams, ReachabilityGraph

pytestmark = pytest.mark.timeout(60)

PARAMS = GraphParams(n_nodes=120, k=8, interpolation_steps=50, seed=5)
FINGERPRINT = graph_fingerprint(PARAMS, "toy robot", "table world")
START, GOAL = np.array([-0.8, -0.6, 0.5]), np.array([0.8, -0.6, 0.5])
OTHER = np.array([-0.7, 0.8, 0.9])


@pytest.fixture(scope="module")
def queried_graph() -> ReachabilityGraph:
    graph = ReachabilityGraph(table_world(), PARAMS)
    graph.build()
    graph.query(START, GOAL)  # checked + removed edges, query nodes, a library entry
    graph.query(GOAL, OTHER)
    return graph


def saved_file(tmp_path, graph) -> str:
    path = tmp_path / "graphs" / "hsr_table.npz"
    save(path, graph, FINGERPRINT)
    return path


def test_round_trip_restores_identical_arrays_library_and_answers(tmp_path, queried_graph):
    path = saved_file(tmp_path, queried_graph)
    loaded = load(path, table_world(), PARAMS, FINGERPRINT)

    original, restored = queried_graph.export_state(), loaded.export_state()
    for field in (
        "points",
        "configurations",
        "node_costs",
        "alive",
        "edge_pairs",
        "edge_costs",
        "edge_checked",
        "removed_pairs",
    ):
        a, b = getattr(original, field), getattr(restored, field)
        assert a.dtype == b.dtype and np.array_equal(a, b), field
    assert original.rng_state == restored.rng_state and original.build == restored.build
    assert [key for key, _ in original.library] == [key for key, _ in restored.library]
    for (_, a), (_, b) in zip(original.library, restored.library):
        assert a.cost == b.cost and a.node_ids == b.node_ids
        np.testing.assert_array_equal(a.configurations, b.configurations)

    hit = loaded.query(GOAL, START)
    assert hit.from_library and hit.node_ids == queried_graph.query(GOAL, START).node_ids
    # A new query (IK, connection, Dijkstra, edge checks) runs identically on both graphs.
    twin = ReachabilityGraph.from_state(table_world(), PARAMS, original)
    fresh_a, fresh_b = twin.query(OTHER, START), loaded.query(OTHER, START)
    assert fresh_a.node_ids == fresh_b.node_ids and fresh_a.cost == fresh_b.cost


def test_file_holds_only_plain_arrays_and_json_metadata(tmp_path, queried_graph):
    path = saved_file(tmp_path, queried_graph)
    with np.load(path, allow_pickle=False) as npz:
        arrays = {name: npz[name] for name in npz.files}
    assert all(a.dtype != object for a in arrays.values())
    metadata = json.loads(arrays["metadata"].tobytes())
    stats = queried_graph.stats()
    assert metadata["format_version"] == graph_store.FORMAT_VERSION and metadata["fingerprint"] == FINGERPRINT
    assert metadata["counts"]["nodes"] == stats.nodes and metadata["counts"]["edges"] == stats.edges
    assert metadata["counts"]["library_entries"] == stats.library_size == 2
    assert len(arrays["library_offsets"]) == 3 and arrays["library_offsets"][-1] == len(arrays["library_points"])
    assert [p.name for p in path.parent.iterdir()] == [path.name], "no temporary file is left behind"


def member_data_offsets(path) -> dict[str, tuple[int, int]]:
    """(first byte, size) of each zip member's stored data, read from its local header."""
    data = path.read_bytes()
    offsets = {}
    with zipfile.ZipFile(path) as archive:
        for info in archive.infolist():
            name_length, extra_length = struct.unpack("<HH", data[info.header_offset + 26 : info.header_offset + 30])
            offsets[info.filename] = (info.header_offset + 30 + name_length + extra_length, info.compress_size)
    return offsets


@pytest.mark.parametrize(
    "member",
    [
        "metadata.npy",
        "points.npy",
        "configurations.npy",
        "edge_pairs.npy",
        "edge_checked.npy",
        "library_configurations.npy",
        "library_node_ids.npy",
    ],
)
@pytest.mark.parametrize("where", [0.0, 0.5, 0.999])
def test_a_flipped_byte_in_any_stored_array_is_detected(tmp_path, queried_graph, member, where):
    path = saved_file(tmp_path, queried_graph)
    first, size = member_data_offsets(path)[member]
    data = bytearray(path.read_bytes())
    data[first + int(where * (size - 1))] ^= 0x10
    path.write_bytes(bytes(data))
    with pytest.raises(GraphStoreError, match="corrupt"):
        load(path, table_world(), PARAMS, FINGERPRINT)


@pytest.mark.parametrize("keep", [0, 100, 0.5, 0.99])
def test_truncated_files_are_detected(tmp_path, queried_graph, keep):
    path = saved_file(tmp_path, queried_graph)
    data = path.read_bytes()
    path.write_bytes(data[: keep if isinstance(keep, int) else int(len(data) * keep)])
    with pytest.raises(GraphStoreError, match="truncated or corrupt"):
        load(path, table_world(), PARAMS, FINGERPRINT)


def test_a_payload_edited_consistently_but_without_a_new_checksum_is_detected(tmp_path, queried_graph):
    path = saved_file(tmp_path, queried_graph)
    with np.load(path, allow_pickle=False) as npz:
        arrays = {name: npz[name] for name in npz.files}
    arrays["edge_costs"] = arrays["edge_costs"] * 1.01  # a valid zip with a changed payload
    np.savez(path, **arrays)
    with pytest.raises(GraphStoreError, match="sha256"):
        load(path, table_world(), PARAMS, FINGERPRINT)


def test_other_format_versions_fingerprints_and_parameters_are_refused(tmp_path, queried_graph):
    path = saved_file(tmp_path, queried_graph)
    with pytest.raises(GraphStoreError, match="another robot, world or parameters.*expected 'other'"):
        load(path, table_world(), PARAMS, "other")
    other_params = dataclasses.replace(PARAMS, k=4)
    with pytest.raises(GraphStoreError, match="k stored 8, requested 4"):
        load(path, table_world(), other_params, FINGERPRINT)

    with np.load(path, allow_pickle=False) as npz:
        arrays = {name: npz[name] for name in npz.files}
    metadata = json.loads(arrays["metadata"].tobytes())
    metadata["format_version"] = 99
    arrays["metadata"] = np.frombuffer(json.dumps(metadata).encode(), dtype=np.uint8)
    np.savez(path, **arrays)
    with pytest.raises(GraphStoreError, match="format version 99.*reads version 1"):
        load(path, table_world(), PARAMS, FINGERPRINT)


def test_missing_file_is_reported(tmp_path):
    with pytest.raises(GraphStoreError, match="no graph file"):
        load(tmp_path / "absent.npz", table_world(), PARAMS, FINGERPRINT)


def test_fingerprint_depends_on_parameters_and_descriptions():
    same_setup = dataclasses.replace(PARAMS, w_x=1)  # an int weight from YAML is the same setup as 1.0
    assert graph_fingerprint(PARAMS, "robot", "world") == graph_fingerprint(same_setup, "robot", "world")
    assert graph_fingerprint(PARAMS, "robot", "world") != graph_fingerprint(PARAMS, "robo", "tworld")
    assert graph_fingerprint(PARAMS, "robot") != graph_fingerprint(dataclasses.replace(PARAMS, seed=6), "robot")


def test_a_failed_save_leaves_the_previous_file_intact(tmp_path, queried_graph, monkeypatch):
    path = saved_file(tmp_path, queried_graph)
    before = path.read_bytes()

    def failing_savez(stream, **arrays):
        stream.write(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(graph_store.np, "savez", failing_savez)
    with pytest.raises(OSError, match="disk full"):
        save(path, queried_graph, FINGERPRINT)
    assert path.read_bytes() == before
    assert [p.name for p in path.parent.iterdir()] == [path.name]


def test_load_or_build_builds_and_saves_then_loads_from_the_cache(tmp_path):
    path = tmp_path / "cache.npz"
    messages = []
    built, from_cache, message = load_or_build(path, table_world(), PARAMS, FINGERPRINT, messages.append)
    assert not from_cache and "no graph file" in message and "saved it to" in message
    cached, from_cache, message = load_or_build(path, table_world(), PARAMS, FINGERPRINT, messages.append)
    assert from_cache and "loaded" in message and messages == [messages[0], message]
    assert np.array_equal(cached.export_state().edge_pairs, built.export_state().edge_pairs)


def test_load_or_build_rebuilds_a_corrupt_or_mismatched_file_and_never_uses_it(tmp_path, queried_graph):
    path = saved_file(tmp_path, queried_graph)
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01
    path.write_bytes(bytes(data))
    messages = []
    graph, from_cache, message = load_or_build(path, table_world(), PARAMS, FINGERPRINT, messages.append)
    assert not from_cache and "corrupt" in message and messages == [message]
    assert graph.stats().library_size == 0 and graph.stats().nodes == PARAMS.n_nodes  # a fresh build
    assert load(path, table_world(), PARAMS, FINGERPRINT).stats().nodes == PARAMS.n_nodes  # and it was saved

    other = graph_fingerprint(PARAMS, "toy robot", "moved table")
    _, from_cache, message = load_or_build(path, table_world(), PARAMS, other, messages.append)
    assert not from_cache and "another robot, world or parameters" in message
    assert load(path, table_world(), PARAMS, other).stats().nodes == PARAMS.n_nodes
