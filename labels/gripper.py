"""Parallel-jaw gripper model (the Franka Panda by default).

Frame (ACRONYM's grasp frame): origin at the gripper base (hand flange), +z the approach direction,
x the closing direction of the fingers, y parallel to the finger pads' width.
All lengths are in metres.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np
import trimesh

__all__ = ["Gripper", "panda"]


@dataclass(frozen=True)
class Gripper:
    """A parallel-jaw gripper described by boxes.

    Attributes:
        name: the gripper type stored in grasp files (``gripper/type``).
        max_aperture: distance between the inner finger faces when fully open (m).
        palm_boxes: ``(B, 2, 3)`` min and max corners of the palm boxes in the gripper frame (m).
        finger_size: ``(3,)`` finger box size along x (thickness), y (width), z (length) (m).
        finger_z: ``(2,)`` z range of the fingers in the gripper frame (m).
        tcp_depth: z of the grasp centre (the line between the contacts) in the gripper frame (m).
    """

    name: str
    max_aperture: float
    palm_boxes: np.ndarray
    finger_size: np.ndarray
    finger_z: np.ndarray
    tcp_depth: float
    _cache: dict = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        if not self.max_aperture > 0:
            raise ValueError(f"gripper {self.name!r}: max_aperture must be > 0, got {self.max_aperture}")
        if not self.finger_z[0] < self.tcp_depth < self.finger_z[1]:
            raise ValueError(f"gripper {self.name!r}: tcp_depth {self.tcp_depth} is not within the fingers")

    def finger_boxes(self, opening: float | None = None) -> np.ndarray:
        """Finger boxes for a given opening.

        Args:
            opening: distance between the inner finger faces (m); defaults to ``max_aperture``.

        Returns:
            ``(2, 2, 3)`` min and max corners of the +x and -x finger in the gripper frame.
        """
        w = self.max_aperture if opening is None else float(opening)
        t, d = self.finger_size[0], self.finger_size[1]
        z0, z1 = self.finger_z
        right = [[w / 2, -d / 2, z0], [w / 2 + t, d / 2, z1]]
        left = [[-w / 2 - t, -d / 2, z0], [-w / 2, d / 2, z1]]
        return np.array([right, left], dtype=np.float64)

    def collision_boxes(self, opening: float | None = None) -> np.ndarray:
        """All boxes of the hand: ``(B + 2, 2, 3)`` min/max corners, palm boxes first, then fingers."""
        return np.concatenate([self.palm_boxes, self.finger_boxes(opening)], axis=0)

    def closing_box(self) -> np.ndarray:
        """``(2, 3)`` min/max corners of the volume swept by the fingers when closing from fully open."""
        d = self.finger_size[1]
        return np.array(
            [[-self.max_aperture / 2, -d / 2, self.finger_z[0]], [self.max_aperture / 2, d / 2, self.finger_z[1]]]
        )

    def collision_mesh(self, opening: float | None = None) -> trimesh.Trimesh:
        """The collision boxes as one mesh (several bodies), in the gripper frame."""
        parts = []
        for lo, hi in self.collision_boxes(opening):
            box = trimesh.creation.box(extents=hi - lo)
            box.apply_translation((lo + hi) / 2)
            parts.append(box)
        return trimesh.util.concatenate(parts)

    def marker_mesh(self, *, radius: float = 0.002, sections: int = 6) -> trimesh.Trimesh:
        """A light marker (four thin cylinders, ACRONYM style) for drawing grasps, gripper frame."""
        key = ("marker", radius, sections)
        if key not in self._cache:
            zp = float(self.palm_boxes[:, 1, 2].max())
            x = self.max_aperture / 2 + self.finger_size[0] / 2
            segments = [
                [[0, 0, 0], [0, 0, zp]],
                [[-x, 0, zp], [x, 0, zp]],
                [[x, 0, zp], [x, 0, self.finger_z[1]]],
                [[-x, 0, zp], [-x, 0, self.finger_z[1]]],
            ]
            parts = [trimesh.creation.cylinder(radius=radius, segment=s, sections=sections) for s in segments]
            self._cache[key] = trimesh.util.concatenate(parts)
        return self._cache[key].copy()

    def control_points(self) -> np.ndarray:
        """``(5, 3)`` control points (base, palm centre, fingertips) in the gripper frame.

        Order: base, palm centre, +x fingertip, -x fingertip, mid between the fingertips. Used for
        grasp-to-grasp distances (mean distance between corresponding points).
        """
        zp = float(self.palm_boxes[:, 1, 2].max())
        x = self.max_aperture / 2
        zt = float(self.finger_z[1])
        return np.array([[0, 0, 0], [0, 0, zp], [x, 0, zt], [-x, 0, zt], [0, 0, zt]], dtype=np.float64)

    def grasp_distances(self, T_a: np.ndarray, T_b: np.ndarray) -> np.ndarray:
        """Control-point distances between grasps.

        Args:
            T_a: ``(N, 4, 4)`` grasp poses.
            T_b: ``(M, 4, 4)`` grasp poses, same frame.

        Returns:
            ``(N, M)`` mean distance (m) between corresponding control points.
        """
        c = self.control_points()
        pa = np.einsum("nij,kj->nki", T_a[:, :3, :3], c) + T_a[:, None, :3, 3]
        pb = np.einsum("nij,kj->nki", T_b[:, :3, :3], c) + T_b[:, None, :3, 3]
        return np.linalg.norm(pa[:, None] - pb[None], axis=-1).mean(axis=-1)


@functools.cache
def panda() -> Gripper:
    """The Franka Emika Panda hand with its standard fingers.

    Dimensions follow the Franka hand's collision geometry in its published description (hand body about
    204 x 63 mm, flange to finger base 58.5 mm, fingertips at 112 mm, 8 cm maximum opening). The palm is one
    box around the hand body and its flange mount; every vertex of ACRONYM's Panda collision mesh lies inside these boxes,
    so checks with them are conservative (see ``docs/gripper.md``).
    """
    palm = np.array(
        [
            [[-0.1022, -0.0318, -0.0262], [0.1042, 0.0318, 0.0662]],  # hand body with its flange mount
        ]
    )
    return Gripper(
        name="panda",
        max_aperture=0.08,
        palm_boxes=palm,
        finger_size=np.array([0.0266, 0.0212, 0.0539]),
        finger_z=np.array([0.0584, 0.1123]),
        tcp_depth=0.1034,
    )
