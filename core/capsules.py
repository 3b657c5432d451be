"""The robot as capsules: one polyline per link from the chain walk, swept by the link's radius.

Link i is the body that moves with joint i: from the origin of the frame in which joint i turns
(a :class:`core.kinematics.Station`) through the points where its constant translations end
(for DH: after ``Tz(d_i)``, then after ``Tx(a_i)``), to the next joint's frame origin; the last
link runs on through the tool offsets to the TCP, so it carries the tool. A DH link with both
``d`` and ``a`` is therefore an L of two capsules rather than one diagonal capsule that would cut
its corner. Links of zero length (coincident frame origins) are spheres. The fixed mount from the
base frame's reference to ``base`` is not a link (model it as an obstacle box if it matters).

All endpoints come from one :func:`core.kinematics.walk_chain` over the N poses (no loop over
poses); the segments are few (about 10 for a 6-axis arm) and pairs are looped over in
:mod:`core.geometry`'s vectorized kernels.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from core.blas import single_threaded_blas
from core.chain import compile_chain
from core.geometry import Box, check_radii, segment_box_distance, segment_distance
from core.kinematics import walk_chain
from core.robot import RobotModel

#: Segments shorter than this (mm) in every pose are dropped (coincident frame origins).
_ZERO_LENGTH_MM = 1e-9


@dataclass(frozen=True)
class LinkCapsules:
    """Capsules of a robot for N poses.

    start, end : arrays, shape (S, N, 3), segment endpoints in the base frame, mm.
    link : array, shape (S,), the link (0-based joint index) each segment moves with.
    radius : array, shape (S,), mm.
    tcp : array, shape (N, 3), TCP positions, mm.
    tool_axes : array, shape (N, 3, 3), ``tool_axes[p, :, a]`` is the tool frame's axis a.
    n_links : number of links (joints).
    """

    start: np.ndarray
    end: np.ndarray
    link: np.ndarray
    radius: np.ndarray
    tcp: np.ndarray
    tool_axes: np.ndarray
    n_links: int

    def take(self, poses: np.ndarray) -> LinkCapsules:
        """The capsules of a subset of the poses (indices or a boolean mask)."""
        return LinkCapsules(
            start=self.start[:, poses],
            end=self.end[:, poses],
            link=self.link,
            radius=self.radius,
            tcp=self.tcp[poses],
            tool_axes=self.tool_axes[poses],
            n_links=self.n_links,
        )

    def tool_point(self, local_mm: np.ndarray) -> np.ndarray:
        """A point fixed in the tool frame (mm, (3,)) in the base frame, shape (N, 3)."""
        return self.tcp + self.tool_axes @ np.asarray(local_mm, dtype=float)

    def tool_vector(self, local: np.ndarray) -> np.ndarray:
        """A direction fixed in the tool frame ((3,)) in the base frame, shape (N, 3)."""
        return self.tool_axes @ np.asarray(local, dtype=float)


def link_capsules(
    model: RobotModel, q_deg: np.ndarray, radii_mm: Sequence[float] | float | np.ndarray
) -> LinkCapsules:
    """The link capsules of ``model`` at joint readings ``q_deg`` (N, n): degrees (mm for a
    prismatic joint).

    ``radii_mm``: one radius (mm) per link, or one for all (field ``link_radii_mm``).
    """
    q = model.check_q(q_deg)
    radii = check_radii(radii_mm, model.n_joints, "link_radii_mm")
    chain = compile_chain(model)
    with single_threaded_blas():
        walk = walk_chain(
            chain, model.parameter_vector(chain.names), model.q_internal(q), stations=True
        )
    joint_stations = [s for s in walk.stations if chain.joint[s.elements[0]] >= 0]
    starts: list[np.ndarray] = []
    ends: list[np.ndarray] = []
    links: list[int] = []
    for i, station in enumerate(joint_stations):
        local = [station.local_origin[0]]
        for point in station.local_origin[1:]:
            if not np.allclose(point, local[-1], atol=_ZERO_LENGTH_MM):
                local.append(point)
        # point[c, pose] = origin + Σ_a v_a · axes[a]  (the station's frame carried to base)
        points = [station.origin + np.einsum("a,acn->cn", v, station.axes) for v in local[1:]]
        points.insert(0, station.origin)
        nxt = joint_stations[i + 1].origin if i + 1 < len(joint_stations) else walk.origin
        points.append(nxt)
        segs = [(a.T, b.T) for a, b in zip(points[:-1], points[1:], strict=True)]
        kept = [s for s in segs if np.max(np.linalg.norm(s[1] - s[0], axis=1)) > _ZERO_LENGTH_MM]
        for a, b in kept or [(points[0].T, points[0].T)]:
            starts.append(a)
            ends.append(b)
            links.append(i)
    link = np.array(links, dtype=int)
    return LinkCapsules(
        start=np.ascontiguousarray(np.stack(starts)),
        end=np.ascontiguousarray(np.stack(ends)),
        link=link,
        radius=radii[link],
        tcp=walk.origin.T.copy(),
        tool_axes=walk.axes.transpose(2, 1, 0).copy(),
        n_links=model.n_joints,
    )


def nonadjacent_pairs(link: np.ndarray) -> np.ndarray:
    """Segment index pairs (P, 2) whose links are not neighbours (|i − j| ≥ 2)."""
    i, j = np.triu_indices(link.size, k=1)
    keep = np.abs(link[i] - link[j]) >= 2
    return np.column_stack([i[keep], j[keep]])


def pair_clearance(caps: LinkCapsules, pairs: np.ndarray) -> np.ndarray:
    """Surface distance (mm, negative when they overlap) of capsule pairs, shape (P, N)."""
    if pairs.size == 0:
        return np.empty((0, caps.tcp.shape[0]))
    i, j = pairs[:, 0], pairs[:, 1]
    dist = segment_distance(caps.start[i], caps.end[i], caps.start[j], caps.end[j])
    return dist - (caps.radius[i] + caps.radius[j])[:, None]


def obstacle_clearance(caps: LinkCapsules, boxes: Sequence[Box]) -> np.ndarray:
    """Surface distance (mm, ≤ −radius inside) of every segment to every box, shape (B, S, N)."""
    out = np.empty((len(boxes),) + caps.start.shape[:2])
    for b, box in enumerate(boxes):  # a handful of boxes; each call covers all segments × poses
        out[b] = segment_box_distance(caps.start, caps.end, box) - caps.radius[:, None]
    return out
