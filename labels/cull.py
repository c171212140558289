"""Scene grasp culling: a grasp whose open gripper touches other scene geometry becomes a failure."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from labels.collide import MeshCollider
from labels.gripper import Gripper

__all__ = ["collision_free_grasps"]


def collision_free_grasps(
    gripper: Gripper,
    collider: MeshCollider,
    T_world_grasps: Sequence[np.ndarray],
    owners: Sequence[int],
) -> list[np.ndarray]:
    """Which grasps are free of every mesh but their own object's.

    All grasps of all objects go through one batched test (:class:`MeshCollider`: Warp BVHs and exact
    separating-axis tests in one launch) and FCL only where that cannot decide (within a micrometre of
    touching), so the result equals checking each grasp alone with FCL: mesh against mesh for the
    ``"mesh"`` hand model, boxes against mesh for ``"boxes"``.

    Args:
        gripper: the gripper, checked fully open (the pre-grasp) with its collision model.
        collider: the scene's meshes, world frame (supports included); its kernel may run in a culling
            worker (:meth:`labels.cull_worker.CullWorker.collider`).
        T_world_grasps: per object, ``(N_k, 4, 4)`` world-frame grasps.
        owners: per object, its mesh index in ``collider`` (its own mesh is ignored).

    Returns:
        Per object, ``(N_k,)`` bool: True where the grasp is collision-free.
    """
    counts = [len(T) for T in T_world_grasps]
    if sum(counts) == 0:
        return [np.ones(0, dtype=bool) for _ in counts]
    T_all = np.concatenate([np.asarray(T, dtype=np.float64).reshape(-1, 4, 4) for T in T_world_grasps])
    exclude = np.repeat(np.asarray(owners, dtype=np.int64), counts)
    free = ~collider.in_collision(gripper, T_all, exclude=exclude)
    return np.split(free, np.cumsum(counts)[:-1])
