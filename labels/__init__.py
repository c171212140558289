"""Grasp data: the gripper model, grasp sets, antipodal sampling, ACRONYM .h5 files, scene culling.

This package never imports ``scenegen``; it works on meshes, poses and its own records. Names load on first
use, so that a light submodule (``labels.cull_worker``, ``labels.diskcache``) can be imported without trimesh.
"""

from labels.lazy import lazy_names

#: Where each public name lives.
_HOMES = {
    "labels.acronym": ("GraspFile", "GraspFileError", "ObjectInfo", "load_grasps", "read_grasp_file", "update_qualities", "write_grasp_file"),
    "labels.antipodal": ("GraspSamplingError", "SamplingResult", "sample_antipodal"),
    "labels.atomic": ("atomic_output",),
    "labels.collide": ("MeshCollider", "bvh_model", "shared_bvh"),
    "labels.raycast": ("RayCaster",),
    "labels.cull": ("collision_free_grasps",),
    "labels.grasps": ("SUCCESS_KEY", "GraspSet", "check_rigid"),
    "labels.gripper": ("HAND_MODELS", "Gripper", "HandModel", "panda"),
}
__getattr__, __dir__ = lazy_names(__name__, _HOMES)

__all__ = [
    "Gripper",
    "HAND_MODELS",
    "HandModel",
    "panda",
    "GraspSet",
    "SUCCESS_KEY",
    "check_rigid",
    "GraspFile",
    "update_qualities",
    "GraspFileError",
    "ObjectInfo",
    "load_grasps",
    "read_grasp_file",
    "write_grasp_file",
    "GraspSamplingError",
    "SamplingResult",
    "sample_antipodal",
    "MeshCollider",
    "bvh_model",
    "shared_bvh",
    "RayCaster",
    "collision_free_grasps",
    "atomic_output",
]
