"""The culling kernel's answer per (grasp, hand piece, mesh), shared by the kernel (:mod:`labels._hand_kernels`),
its launch (:mod:`labels.hand_status`) and FCL's part in :class:`labels.collide.MeshCollider`: plain integers, so
that reading an answer imports no Warp."""

__all__ = ["OVERLAP", "SEPARATED", "UNDECIDED"]

#: apart by more than ``eps`` on some separating axis
SEPARATED = 0
#: overlapping by more than ``eps`` on every axis
OVERLAP = 1
#: within ``eps`` of touching (or parallel triangles): FCL decides
UNDECIDED = 2
