"""Grasp data: the gripper model, grasp sets, antipodal sampling, ACRONYM .h5 files, scene culling.

This package never imports ``scenegen``; it works on meshes, poses and its own records.
"""

from labels.acronym import GraspFile, GraspFileError, ObjectInfo, load_grasps, read_grasp_file, update_qualities, write_grasp_file
from labels.antipodal import GraspSamplingError, SamplingResult, sample_antipodal
from labels.atomic import atomic_output
from labels.collide import MeshCollider, bvh_model, shared_bvh
from labels.raycast import RayCaster
from labels.cull import collision_free_grasps
from labels.grasps import SUCCESS_KEY, GraspSet, check_rigid
from labels.gripper import HAND_MODELS, Gripper, HandModel, panda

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
