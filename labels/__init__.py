"""Grasp data: the gripper model, grasp sets, antipodal sampling, ACRONYM .h5 files, scene culling.

This package never imports ``scenegen``; it works on meshes, poses and its own records. Names load on first
use, so that a light submodule (``labels.cull_worker``, ``labels.diskcache``) can be imported without trimesh.
"""

import lazy_loader

#: Where each public name lives.
_HOMES = {
    "acronym": ("GraspFile", "GraspFileError", "ObjectInfo", "load_grasps", "read_grasp_file", "update_qualities", "write_grasp_file"),
    "antipodal": ("GraspSamplingError", "SamplingResult", "sample_antipodal"),
    "atomic": ("atomic_output",),
    "collide": ("MeshCollider", "bvh_model", "shared_bvh"),
    "raycast": ("RayCaster",),
    "cull": ("collision_free_grasps",),
    "grasps": ("SUCCESS_KEY", "GraspSet", "check_rigid"),
    "gripper": ("HAND_MODELS", "Gripper", "HandModel", "panda"),
}
__getattr__, __dir__, __all__ = lazy_loader.attach(__name__, submod_attrs=_HOMES)
