"""The safe-space roadmap rebuilt from an earlier one (incremental replanning) equals a roadmap
built from scratch: the same components, the same passed edge tests, the same reachability,
whether the change adds a free-standing block, walls off a pocket, cuts the space in two
(beyond any box around the change) or removes a separating wall."""

from __future__ import annotations

import numpy as np
import pytest

from skyplan.geometry.paths import FreeSpace, canonical_labels
from tests.routing_scenes import slab_map as _map

SAFETY = 1.0


def _space(vm, reuse=None) -> FreeSpace:
    return FreeSpace(vm, SAFETY, 1.0, 8.0, stride=2, reuse=reuse)


BLOCK = ((10, 10, 0), (18, 16, 12))            # stands in the west, both maps
NEW_BLOCK = ((40, 4, 0), (48, 10, 10))
# a closed ring of walls (a courtyard) in the east: its inside is cut off from the rest
RING = [((36, 14, 0), (54, 16, 20)), ((36, 32, 0), (54, 34, 20)),
        ((36, 14, 0), (38, 34, 20)), ((52, 14, 0), (54, 34, 20))]
WALL = ((30, 0, 0), (32, 80, 20))              # from side to side, floor to ceiling

CASES = {
    "new block": ([BLOCK], [BLOCK, NEW_BLOCK]),
    "walled pocket": ([BLOCK], [BLOCK, *RING]),
    "cut in two": ([BLOCK], [BLOCK, WALL]),
    "wall removed": ([BLOCK, WALL], [BLOCK]),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_reused_roadmap_equals_a_fresh_one(case):
    before, after = CASES[case]
    old = _space(_map(*before))
    old.node_components()
    vm = _map(*after)
    inc, full = _space(vm, old.tests), _space(vm)
    lab_inc, lab_full = inc.node_components(), full.node_components()
    assert np.array_equal(lab_inc, lab_full)
    assert np.array_equal(inc.tests.passed, full.tests.passed)
    assert np.array_equal(inc.tests.labels, full.tests.labels)
    # only a change that may split the space beyond a box around it builds the whole graph
    assert (inc._graph is None) == (case != "cut in two"), case
    # reachability from a point in the west, for points all over the grid
    rng = np.random.default_rng(3)
    pts = rng.uniform([1, 1, 1.5], [31, 23, 7.5], (400, 3))
    src = np.array([[3.0, 3.0, 4.0]])
    assert np.array_equal(inc.reachable(src, pts), full.reachable(src, pts))
    # and the components are what the geometry says
    east, west, court = np.array([29.0, 12.0, 4.0]), np.array([3.0, 3.0, 4.0]), \
        np.array([22.5, 12.0, 4.0])

    def label(p):
        i = tuple(np.rint(p / inc._h).astype(int))
        return lab_inc[inc._node_id[i]]

    assert (label(east) == label(west)) == (case != "cut in two")
    assert (label(court) == label(west)) == (case not in ("walled pocket", "cut in two"))


def test_canonical_labels_number_by_first_element():
    assert canonical_labels(np.array([5, 5, 2, 7, 2, 5])).tolist() == [0, 0, 1, 2, 1, 0]


def test_tests_of_the_same_map_are_reused_without_a_segment_test(monkeypatch):
    vm = _map(BLOCK, WALL)
    first = _space(vm)
    first.node_components()
    calls = []
    seg = type(vm).segment_clearance

    def counted(self, a, b, step=None):
        calls.append(len(a))
        return seg(self, a, b, step)

    again, fresh = _space(vm, first.tests), _space(vm)
    monkeypatch.setattr(type(vm), "segment_clearance", counted)
    again._build()
    assert sum(calls) == 0 and again.edges_reused > 0   # every lattice edge test reused
    fresh._build()
    assert sum(calls) > 0
    assert np.array_equal(again.tests.passed, fresh.tests.passed)
    assert (again._graph != fresh._graph).nnz == 0
    # around the block (west of the wall) and through the wall (unreachable)
    a = np.array([3.0, 3.0, 4.0])
    targets = np.array([[11.0, 7.0, 3.0], [12.0, 9.0, 2.5], [29.0, 12.0, 4.0]])
    got, want = again.shortest_paths(a, targets), fresh.shortest_paths(a, targets)
    assert got[2] is None and want[2] is None
    assert max(len(p) for p in want[:2]) > 2                       # a detour, not a segment
    assert all(np.array_equal(p, q) for p, q in zip(got[:2], want[:2], strict=True))
