"""The grasp set record and pose checks."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["GraspSet", "check_rigid", "SUCCESS_KEY"]

#: Quality dataset that holds the binary outcome of a label source (ACRONYM's name).
SUCCESS_KEY = "object_in_gripper"
#: Label sources in order of preference when a caller does not name one.
SOURCE_PREFERENCE = ("flex", "calibrated", "warp")


def check_rigid(T: np.ndarray, *, what: str, atol: float = 1e-4) -> np.ndarray:
    """Check that ``T`` holds rigid 4x4 transforms and return it as float64.

    Args:
        T: ``(4, 4)`` or ``(N, 4, 4)`` homogeneous transforms.
        what: a name for error messages (e.g. ``"grasps.h5: grasps/transforms"``).
        atol: tolerance on orthonormality and on the last row.

    Raises:
        ValueError: wrong shape, non-finite values, a rotation that is not orthonormal with determinant
            +1, or a last row other than (0, 0, 0, 1).
    """
    T = np.asarray(T, dtype=np.float64)
    if T.shape[-2:] != (4, 4) or T.ndim not in (2, 3):
        raise ValueError(f"{what}: expected (4,4) or (N,4,4) transforms, got shape {T.shape}")
    Tb = T.reshape(-1, 4, 4)
    bad = ~np.isfinite(Tb).all(axis=(1, 2))
    if bad.any():
        raise ValueError(f"{what}: {int(bad.sum())} transform(s) hold NaN or inf (first at index {int(np.argmax(bad))})")
    R = Tb[:, :3, :3]
    ortho = np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max(axis=(1, 2)) > atol
    det = np.abs(np.linalg.det(R) - 1.0) > atol
    row = np.abs(Tb[:, 3] - [0, 0, 0, 1]).max(axis=1) > atol
    bad = ortho | det | row
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(f"{what}: {int(bad.sum())} transform(s) are not rigid (first at index {i})")
    return T


@dataclass
class GraspSet:
    """Grasps of one object, in one frame.

    Attributes:
        transforms: ``(N, 4, 4)`` float64 gripper poses (``T_frame_gripper``; ACRONYM gripper frame).
        qualities: label source -> metric name -> ``(N,)`` array; e.g.
            ``qualities["flex"]["object_in_gripper"]``. A source with no entries means "unknown".
    """

    transforms: np.ndarray
    qualities: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.transforms = np.asarray(self.transforms, dtype=np.float64).reshape(-1, 4, 4)
        n = len(self.transforms)
        for source, metrics in self.qualities.items():
            for name, values in metrics.items():
                if np.shape(values) != (n,):
                    raise ValueError(f"quality {source}/{name} has shape {np.shape(values)}, expected ({n},)")

    def __len__(self) -> int:
        return len(self.transforms)

    @property
    def sources(self) -> list[str]:
        """Label sources with a success dataset."""
        return [s for s, m in self.qualities.items() if SUCCESS_KEY in m]

    def label_source(self, source: str | None = None) -> str | None:
        """The source used for :meth:`success`: ``source`` if given, else flex, else calibrated
        (labels calibrated to a reference, ``scenegen calibrate``), else warp, else None."""
        if source is not None:
            if source not in self.sources:
                raise KeyError(f"no labels from source {source!r}; have {self.sources}")
            return source
        for s in (*SOURCE_PREFERENCE, *self.sources):
            if s in self.sources:
                return s
        return None

    def success_of(self, source: str | None = None) -> np.ndarray | None:
        """``(N,)`` bool success mask from a label source (default: the preferred one present), or None if
        the grasps are unlabelled. (A method, as it takes the source; :attr:`scenegen.SceneGrasps.success` is
        the property of grasps already judged in a scene.)"""
        s = self.label_source(source)
        if s is None:
            return None
        return np.asarray(self.qualities[s][SUCCESS_KEY]) > 0

    def success(self, source: str | None = None) -> np.ndarray | None:
        """Renamed :meth:`success_of`; forwards with a DeprecationWarning for one release."""
        import warnings

        warnings.warn("GraspSet.success() is GraspSet.success_of() now", DeprecationWarning, stacklevel=2)
        return self.success_of(source)

    def transformed(self, T_new_frame: np.ndarray) -> GraspSet:
        """The same grasps expressed in another frame: ``T_new_gripper = T_new_frame @ T_frame_gripper``."""
        T = np.asarray(T_new_frame, dtype=np.float64)
        return GraspSet(T @ self.transforms, {s: dict(m) for s, m in self.qualities.items()})

    def subset(self, index: np.ndarray) -> GraspSet:
        """The grasps at ``index`` (an int array or a bool mask of length N)."""
        q = {s: {k: np.asarray(v)[index] for k, v in m.items()} for s, m in self.qualities.items()}
        return GraspSet(self.transforms[index], q)
