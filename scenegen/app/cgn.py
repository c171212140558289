"""Contact-GraspNet export of a dataset (the layout its training loader reads).

``CGN_ROOT/scene_contacts/NNNNNN.npz`` (plain ``np.savez``; string arrays, never object arrays):

    obj_paths             (K,) str      mesh paths relative to CGN_ROOT, under meshes/
    obj_scales            (K,) float64  scale applied to each mesh file (1.0: meshes are written in metres)
    obj_transforms        (K, 4, 4)     pose of each mesh after Contact-GraspNet centres it on its vertex mean
    grasp_transforms      (N, 4, 4)     world-frame grasps that succeed and are collision-free
    scene_contact_points  (N, 2, 3)     the two finger contacts of each grasp, world frame
    obj_grasp_idcs        (K,) int64    end index (exclusive) of each object's grasps in grasp_transforms

Contact-GraspNet's loader adds its own table (a 1.0 x 1.2 x 0.6 m box centred at the origin, top at
z = 0.3), so only scenes built on the ``demo:cgn_table`` support can be exported.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np

from labels import Gripper, atomic_output, panda
from scenegen.errors import DatasetError

__all__ = ["export_contact_graspnet", "finger_contacts", "CGN_SUPPORT"]

log = logging.getLogger(__name__)
CGN_SUPPORT = "demo:cgn_table"


def finger_contacts(
    mesh_world,
    T_world_grasps: np.ndarray,
    *,
    gripper: Gripper | None = None,
    aperture: float | None = None,
    tcp_depth: float | None = None,
):
    """Where each finger first touches the object when closing along the grasp's x axis.

    Rays from each open finger's inner face at the grasp centre, towards the other finger; the aperture
    and the grasp centre's depth are the gripper's (default the Panda) unless given.

    Returns:
        ``(N, 2, 3)`` contacts (+x finger, -x finger) and ``(N,)`` bool: both found.
    """
    from labels.raycast import RayCaster

    g = gripper or panda()
    half = (aperture or g.max_aperture) / 2
    depth = g.tcp_depth if tcp_depth is None else tcp_depth
    caster = RayCaster(mesh_world)
    x = T_world_grasps[:, :3, 0]
    centre = T_world_grasps[:, :3, 3] + depth * T_world_grasps[:, :3, 2]
    origins = np.concatenate([centre + half * x, centre - half * x])
    dirs = np.concatenate([-x, x])
    t, _ = caster.cast(origins, dirs)
    hit = np.isfinite(t) & (t <= 2 * half)
    pts = origins + np.where(hit, t, 0)[:, None] * dirs
    n = len(T_world_grasps)
    return np.stack([pts[:n], pts[n:]], axis=1), hit[:n] & hit[n:]


def export_contact_graspnet(
    dataset_dir: str | os.PathLike[str], out: str | os.PathLike[str], *, gripper: Gripper | None = None
) -> list[Path]:
    """Export every finished scene of a dataset; returns the written scene files.

    Args:
        gripper: the gripper of the dataset's grasps (default the Panda), for the finger contacts.

    Raises:
        DatasetError: a scene's support is not ``demo:cgn_table`` (the loader assumes that table), or its
            grasps were culled for another gripper.
    """
    gripper = gripper or panda()
    from scenegen.dataset_files import Dataset

    ds = Dataset(dataset_dir)
    out = Path(out)
    created = not out.exists()  # a refused or failed export removes what it made
    try:
        return _export(ds, out, gripper)
    except BaseException:
        import shutil

        if created:
            shutil.rmtree(out, ignore_errors=True)
        else:
            shutil.rmtree(out / ".tmp", ignore_errors=True)
        raise


def _export(ds, out: Path, gripper: Gripper) -> list[Path]:
    (out / "meshes").mkdir(parents=True, exist_ok=True)
    written = []
    tmp_dir = out / ".tmp"
    tmp_dir.mkdir(parents=True, exist_ok=True)
    for name, item in zip(ds.names, ds):
        scene = item.scene
        if scene.support.asset.source != CGN_SUPPORT:
            raise DatasetError(
                f"{item.path}: support {scene.support.asset.source!r}; Contact-GraspNet's loader assumes its own table, "
                f"so make the dataset with --support {CGN_SUPPORT}"
            )
        if scene.hand_model is not None and scene.hand_model.split("/")[0] != gripper.name:
            raise DatasetError(f"{item.path}: grasps of gripper {scene.hand_model!r}, not {gripper.name!r}")
        paths, scales, transforms, grasps, contacts, ends = [], [], [], [], [], []
        for o in scene.placed:
            rel = f"meshes/{name}_{o.name}.obj"
            with atomic_output(out / rel) as tmp:
                o.asset.mesh.export(tmp)
            mean = np.asarray(o.asset.mesh.vertices).mean(axis=0)
            T = o.T_world_object.copy()
            T[:3, 3] = T[:3, :3] @ mean + T[:3, 3]  # the loader centres the mesh on its vertex mean first
            paths.append(rel)
            scales.append(1.0)
            transforms.append(T)
            if o.grasps is not None and o.grasps.success.any():
                G = o.grasps.transforms[o.grasps.success]
                c, ok = finger_contacts(o.mesh_world, G, gripper=gripper)
                grasps.append(G[ok])
                contacts.append(c[ok])
            ends.append(sum(len(g) for g in grasps))
        arrays = {
            "obj_paths": np.array(paths, dtype=str),
            "obj_scales": np.array(scales, dtype=np.float64),
            "obj_transforms": np.array(transforms, dtype=np.float64).reshape(-1, 4, 4),
            "grasp_transforms": np.concatenate(grasps) if grasps else np.zeros((0, 4, 4)),
            "scene_contact_points": np.concatenate(contacts) if contacts else np.zeros((0, 2, 3)),
            "obj_grasp_idcs": np.array(ends, dtype=np.int64),
        }
        # written outside scene_contacts/, then renamed in: the loader reads every file in that folder
        final = out / "scene_contacts" / f"{name}.npz"
        final.parent.mkdir(parents=True, exist_ok=True)
        tmp = tmp_dir / f"{name}.npz"
        np.savez(tmp, **arrays)
        os.replace(tmp, final)
        written.append(final)
    tmp_dir.rmdir()
    return written
