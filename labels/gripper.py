"""Parallel-jaw gripper model (the Franka Panda by default).

Frame (ACRONYM's grasp frame): origin at the gripper base (hand flange), +z the approach direction,
x the closing direction of the fingers, y parallel to the finger pads' width.
All lengths are in metres.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass, field
from typing import Literal, get_args

import numpy as np
import trimesh

__all__ = ["Gripper", "HAND_MODELS", "HandModel", "panda"]

#: The collision models of a hand: ``"mesh"`` (its convex collision pieces, exact) and ``"boxes"`` (solid
#: boxes enclosing them: conservative, never calls a colliding grasp free, rejects some feasible ones).
HandModel = Literal["mesh", "boxes"]
HAND_MODELS: tuple[HandModel, ...] = get_args(HandModel)


def box_meshes(boxes: np.ndarray) -> list[trimesh.Trimesh]:
    """``(B, 2, 3)`` min/max corners as B closed box meshes (same frame)."""
    meshes = []
    for lo, hi in np.asarray(boxes, dtype=np.float64).reshape(-1, 2, 3):
        box = trimesh.creation.box(extents=hi - lo)
        box.apply_translation((lo + hi) / 2)
        meshes.append(box)
    return meshes


@dataclass(frozen=True)
class Gripper:
    """A parallel-jaw gripper: its collision geometry as convex pieces, and enclosing boxes.

    Attributes:
        name: the gripper type stored in grasp files (``gripper/type``).
        max_aperture: distance between the inner finger faces when fully open (m).
        palm_boxes: ``(B, 2, 3)`` min and max corners of the palm boxes in the gripper frame (m).
        finger_size: ``(3,)`` finger box size along x (thickness), y (width), z (length) (m).
        finger_z: ``(2,)`` z range of the fingers in the gripper frame (m).
        tcp_depth: z of the grasp centre (the line between the contacts) in the gripper frame (m).
        palm_points: ``(P, 3)`` points whose convex hull is the hand body, gripper frame (m); None: the
            palm boxes are the only geometry.
        finger_points: ``(Q, 3)`` points whose convex hull is the +x finger with its inner face at x = 0
            (the -x finger is its mirror image), gripper frame otherwise (m); None: the finger boxes.
        collision: which model collision checks use, one of :data:`HAND_MODELS`.
    """

    name: str
    max_aperture: float
    palm_boxes: np.ndarray
    finger_size: np.ndarray
    finger_z: np.ndarray
    tcp_depth: float
    palm_points: np.ndarray | None = field(default=None, repr=False)
    finger_points: np.ndarray | None = field(default=None, repr=False)
    collision: HandModel = "mesh"
    _cache: dict = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        if not self.max_aperture > 0:
            raise ValueError(f"gripper {self.name!r}: max_aperture must be > 0, got {self.max_aperture}")
        if not self.finger_z[0] < self.tcp_depth < self.finger_z[1]:
            raise ValueError(f"gripper {self.name!r}: tcp_depth {self.tcp_depth} is not within the fingers")
        if self.collision not in HAND_MODELS:
            raise ValueError(f"gripper {self.name!r}: collision model {self.collision!r} is not one of {HAND_MODELS}")
        if self.collision == "mesh" and (self.palm_points is None or self.finger_points is None):
            raise ValueError(f"gripper {self.name!r}: the mesh collision model needs palm_points and finger_points")

    def __getstate__(self) -> dict:
        # the cache holds derived geometry (trimesh pieces); rebuilt where unpickled
        state = dict(self.__dict__)
        state["_cache"] = {}
        return state

    def __setstate__(self, state: dict) -> None:
        for k, v in state.items():
            object.__setattr__(self, k, v)

    def content(self) -> list:
        """Every field that defines this gripper, as arrays and numbers (a ``name`` string as its bytes): the
        inputs of a content key (:func:`labels.diskcache.cached_arrays`) for what is derived from the gripper.
        A field added to the class is part of it."""
        out: list = []
        for f in dataclasses.fields(self):
            if f.name == "_cache":
                continue
            v = getattr(self, f.name)
            if v is None:
                out.append(np.zeros(0))
            elif isinstance(v, str):
                out.append(np.frombuffer(v.encode(), dtype=np.uint8))
            else:
                out.append(v)
        return out

    @property
    def hand_model(self) -> str:
        """A name for the collision geometry in use, recorded in scene files (e.g. ``panda/mesh``)."""
        return f"{self.name}/{self.collision}"

    def with_collision(self, collision: str) -> Gripper:
        """The same gripper checked with another collision model (one of :data:`HAND_MODELS`)."""
        if collision == self.collision:
            return self
        return dataclasses.replace(self, collision=collision, _cache={})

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
        """The box model: ``(B + 2, 2, 3)`` min/max corners, palm boxes first, then the +x and -x finger.

        Each box is grown, where needed, to enclose the convex piece it stands for (``palm_points``,
        ``finger_points``), so that a grasp the boxes call free is free for the pieces too.
        """
        boxes = np.concatenate([self.palm_boxes, self.finger_boxes(opening)], axis=0)
        if self.palm_points is not None and self.finger_points is not None:
            right, left = self._finger_points_at(opening)
            # several palm boxes: the record's own boxes must already enclose the body
            grow = [(-2, right), (-1, left)] + ([(0, self.palm_points)] if len(self.palm_boxes) == 1 else [])
            for k, pts in grow:
                boxes[k, 0] = np.minimum(boxes[k, 0], pts.min(axis=0))
                boxes[k, 1] = np.maximum(boxes[k, 1], pts.max(axis=0))
        return boxes

    def closing_box(self) -> np.ndarray:
        """``(2, 3)`` min/max corners of the volume swept by the fingers when closing from fully open."""
        d = self.finger_size[1]
        return np.array(
            [[-self.max_aperture / 2, -d / 2, self.finger_z[0]], [self.max_aperture / 2, d / 2, self.finger_z[1]]]
        )

    def _finger_points_at(self, opening: float | None) -> tuple[np.ndarray, np.ndarray]:
        """``finger_points`` placed for ``opening`` (default fully open): the +x and the -x finger's."""
        w = self.max_aperture if opening is None else float(opening)
        right = self.finger_points + [w / 2, 0.0, 0.0]
        return right, right * [-1.0, 1.0, 1.0]

    def collision_pieces(self, opening: float | None = None) -> list[trimesh.Trimesh]:
        """The hand's collision geometry for the model in use, as closed convex pieces.

        Args:
            opening: distance between the inner finger faces (m); defaults to ``max_aperture``.

        Returns:
            Gripper-frame meshes: the palm piece(s), then the +x and the -x finger. For the ``"mesh"`` model
            these are the convex hulls of ``palm_points`` and ``finger_points``; for ``"boxes"``, the boxes of
            :meth:`collision_boxes`.
        """
        w = self.max_aperture if opening is None else float(opening)
        key = ("pieces", self.collision, w)
        if key not in self._cache:
            if self.collision == "boxes":
                pieces = box_meshes(self.collision_boxes(w))
            else:
                right, left = self._finger_points_at(w)
                pieces = [trimesh.convex.convex_hull(np.asarray(p, dtype=np.float64)) for p in (self.palm_points, right, left)]
            self._cache[key] = pieces
        return [p.copy() for p in self._cache[key]]

    def collision_mesh(self, opening: float | None = None) -> trimesh.Trimesh:
        """The collision pieces as one mesh (several closed bodies), gripper frame."""
        return trimesh.util.concatenate(self.collision_pieces(opening))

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


#: The Panda hand body, measured in cross-sections (mm): height z, x extent (lo, hi), and the half-width in y
#: at 7 cosine-spaced x positions from lo + 1.5 to hi - 1.5 mm (the x ends keep the nearest half-width).
#: Measured on the Panda collision mesh that ACRONYM distributes (its hand body, from Franka's ``hand.stl``);
#: no vertex of it is stored here. The hull of these 72 points is within 2.6 mm of that mesh's body.
_PANDA_PALM_SECTIONS_MM = np.array(
    [
        [-25.9, 32.9, 89.3, 3.9, 4.1, 4.2, 4.3, 4.4, 4.1, 3.3],
        [-18.0, -14.6, 99.5, 12.4, 13.0, 13.7, 13.1, 10.6, 6.6, 2.9],
        [-9.0, -75.6, 103.7, 22.4, 24.1, 25.8, 22.8, 18.1, 12.1, 5.2],
        [0.0, -91.2, 103.9, 23.9, 25.9, 28.6, 31.1, 22.9, 16.9, 7.0],
        [20.0, -97.3, 103.1, 22.2, 23.9, 26.8, 28.3, 24.2, 18.4, 11.2],
        [45.0, -100.3, 101.3, 19.6, 21.0, 22.1, 22.1, 22.1, 19.4, 16.7],
        [60.0, -99.8, 99.9, 15.8, 18.3, 18.3, 18.3, 18.3, 18.3, 14.9],
        [66.0, -95.3, 95.4, 15.9, 16.9, 16.9, 16.9, 16.8, 16.7, 15.6],
    ]
)

#: Franka's finger collision boxes (franka_ros, ``franka_description/robots/hand.xacro``, Apache-2.0), in the
#: left finger's frame (y: away from the other finger, the inner face at y = 0; z: along the finger from
#: its joint, 58.4 mm above the flange): centre (m), size (m), rotation about x (rad).
_PANDA_FINGER_BOXES = (
    ((0.0, 18.5e-3, 11e-3), (22e-3, 15e-3, 20e-3), 0.0),  # screw mount
    ((0.0, 6.8e-3, 2.2e-3), (22e-3, 8.8e-3, 3.8e-3), 0.0),  # carriage sledge
    ((0.0, 15.9e-3, 28.35e-3), (17.5e-3, 7e-3, 23.5e-3), np.pi / 6),  # diagonal finger
    ((0.0, 7.58e-3, 45.25e-3), (17.5e-3, 15.2e-3, 18.5e-3), 0.0),  # rubber tip
)
_PANDA_FINGER_JOINT_Z = 0.0584


def _section_points(sections_mm: np.ndarray) -> np.ndarray:
    """``(8 * rows, 3)`` points (m) of cross-section rows ``[z, x_lo, x_hi, w_1..w_k]`` (mm), both y sides."""
    pts = []
    for z, lo, hi, *ws in np.asarray(sections_mm, dtype=np.float64) * 1e-3:
        k = len(ws)
        xs = lo + 0.0015 + (hi - lo - 0.003) * (1 - np.cos(np.linspace(0, np.pi, k))) / 2
        xs = np.r_[lo, xs, hi]
        ws = np.r_[ws[0], ws, ws[-1]]
        for x, w in zip(xs, ws):
            pts += [(x, w, z), (x, -w, z)]
    return np.asarray(pts)


def _finger_points(boxes, joint_z: float) -> np.ndarray:
    """Corners of finger boxes given in a franka finger frame, in the gripper frame of the +x finger.

    The finger frame's y (away from the other finger) becomes gripper x, its x gripper y, its z is shifted
    by the finger joint's height ``joint_z``.
    """
    signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1], indexing="ij")).reshape(3, -1).T
    pts = []
    for centre, size, angle in boxes:
        c, s = np.cos(angle), np.sin(angle)
        R = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
        corners = (signs * np.asarray(size) / 2) @ R.T + centre
        pts.append(corners[:, [1, 0, 2]] + [0.0, 0.0, joint_z])
    return np.concatenate(pts)


@functools.cache
def panda(collision: HandModel = "mesh") -> Gripper:
    """The Franka Emika Panda hand with its standard fingers.

    Args:
        collision: ``"mesh"`` (default): the hand body and the two fingers as convex pieces (see
            ``docs/gripper.md``): the finger is the hull of Franka's published finger collision boxes, the
            body a hull of measured cross-sections. ``"boxes"``: one box around the body and its flange mount
            and one per finger, enclosing the pieces (conservative: rejects grasps the real hand can make).

    The boxes and the other dimensions follow Franka's published description (hand body about 204 x 63 mm,
    finger joints 58.4 mm above the flange, fingertips at 112 mm, 8 cm maximum opening, TCP at 103.4 mm).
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
        palm_points=_section_points(_PANDA_PALM_SECTIONS_MM),
        finger_points=_finger_points(_PANDA_FINGER_BOXES, _PANDA_FINGER_JOINT_Z),
        collision=collision,
    )
