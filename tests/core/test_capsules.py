"""Link capsules from the chain walk: endpoints against sub-chain forward kinematics."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from core.capsules import link_capsules, nonadjacent_pairs, obstacle_clearance, pair_clearance
from core.geometry import Box
from core.kinematics import tcp_positions
from core.robot import Frame, load_example


def test_link_polylines_run_through_every_joint_frame_and_end_at_the_tcp() -> None:
    model = load_example("seed")
    rng = np.random.default_rng(1)
    q = rng.uniform(-120, 120, size=(25, model.n_joints))
    caps = link_capsules(model, q, 50.0)
    np.testing.assert_allclose(caps.tcp, tcp_positions(model, q), atol=1e-9)
    last = np.flatnonzero(caps.link == model.n_joints - 1)[-1]
    np.testing.assert_allclose(caps.end[last], caps.tcp, atol=1e-9)
    for k in range(1, model.n_joints):
        # Link k starts at frame k's origin: the TCP of the first k joints without a tool.
        sub = replace(model, joints=model.joints[:k], tool=Frame())
        first = np.flatnonzero(caps.link == k)[0]
        np.testing.assert_allclose(caps.start[first], tcp_positions(sub, q[:, :k]), atol=1e-9)
    # Segments of one link are contiguous (a polyline).
    for k in range(model.n_joints):
        idx = np.flatnonzero(caps.link == k)
        np.testing.assert_allclose(caps.end[idx[:-1]], caps.start[idx[1:]], atol=1e-9)


def test_seed_links_are_the_published_lengths() -> None:
    model = load_example("seed")
    caps = link_capsules(model, np.zeros((1, 6)), [60, 50, 50, 40, 40, 30])
    lengths = np.linalg.norm(caps.end - caps.start, axis=2)[:, 0]
    # Link 1 is a sphere (d1 = a1 = 0); a2 = 350, d3 = 80, d4 = 350, d5 = -60; tool -35 then 380.
    np.testing.assert_allclose(lengths, [0, 350, 80, 350, 60, 35, 380], atol=1e-9)
    assert caps.link.tolist() == [0, 1, 2, 3, 4, 5, 5]
    assert caps.radius.tolist() == [60, 50, 50, 40, 40, 30, 30]


def test_pair_and_obstacle_clearance_shapes_and_values() -> None:
    model = load_example("seed")
    q = np.zeros((3, 6))
    caps = link_capsules(model, q, 10.0)
    pairs = nonadjacent_pairs(caps.link)
    assert all(abs(caps.link[i] - caps.link[j]) >= 2 for i, j in pairs)
    gap = pair_clearance(caps, pairs)
    assert gap.shape == (len(pairs), 3)
    # A box around the TCP: the tool's capsule is inside (clearance = -radius).
    tcp = caps.tcp[0]
    box = Box(min_mm=tuple(tcp - 5), max_mm=tuple(tcp + 5))
    out = obstacle_clearance(caps, [box])
    assert out.shape == (1, caps.link.size, 3)
    assert out[0, -1, 0] == -10.0


def test_mdh_chain_polylines_are_contiguous_and_end_at_the_tcp() -> None:
    model = load_example("puma560")
    q = np.random.default_rng(2).uniform(-90, 90, size=(10, model.n_joints))
    caps = link_capsules(model, q, 30.0)
    np.testing.assert_allclose(caps.end[-1], tcp_positions(model, q), atol=1e-9)
    np.testing.assert_allclose(caps.end[:-1], caps.start[1:], atol=1e-9)  # one polyline
    assert sorted(set(caps.link.tolist())) == list(range(model.n_joints))
    # Total polyline length is pose-independent (rigid links), equal at every pose.
    length = np.linalg.norm(caps.end - caps.start, axis=2).sum(axis=0)
    np.testing.assert_allclose(length, length[0], atol=1e-9)


@pytest.mark.parametrize("name", ["iiwa14", "ur10_urdf", "puma560_track"])
def test_urdf_and_prismatic_chains_get_capsules_through_their_joint_origins(name: str) -> None:
    # URDF robots (and a prismatic track) lower to the same chain: one polyline per movable
    # joint through its origin frame, ending at the TCP, rigid between joints.
    model = load_example(name)
    lim = model.joint_limits_deg()
    q = np.random.default_rng(4).uniform(lim[:, 0], lim[:, 1], size=(12, model.n_joints))
    caps = link_capsules(model, q, 40.0)
    np.testing.assert_allclose(caps.end[-1], tcp_positions(model, q), atol=1e-9)
    assert sorted(set(caps.link.tolist())) == list(range(model.n_joints))
    for k in range(model.n_joints):
        idx = np.flatnonzero(caps.link == k)
        np.testing.assert_allclose(caps.end[idx[:-1]], caps.start[idx[1:]], atol=1e-9)
