"""Host-side API of the Warp shake simulator: labels grasps the way ACRONYM's FleX runs did.

``shake(asset, grasps)`` runs one environment per grasp, all grasps of an object in one kernel launch per
step (:mod:`sim._kernels`), and returns ACRONYM-style quality arrays. On CPU the batch is split over
processes (Warp's CPU kernels run on one thread); on CUDA the step loop is captured as a CUDA graph.
"""

from __future__ import annotations

import logging
import os
import re
from collections.abc import Callable
from dataclasses import dataclass, replace
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import get_context

import numpy as np
from scipy.spatial.transform import Rotation

from labels import GraspSet, Gripper, panda
from labels.antipodal import sample_surface
from labels.processes import watch_parent
from labels.warp_init import init_warp
from sim.config import ShakeConfig

__all__ = ["shake", "check_device", "SOURCE", "QUALITY_KEYS", "FLOAT_QUALITY_KEYS"]

log = logging.getLogger(__name__)

#: The label source name our simulator writes under (never "flex").
SOURCE = "warp"
QUALITY_KEYS = (
    "object_in_gripper",
    "object_motion_during_closing_linear",
    "object_motion_during_closing_angular",
    "object_motion_during_shaking_linear",
    "object_motion_during_shaking_angular",
    "started_in_collision",
    "non_finite",
    "success_fraction",
)
#: The quality arrays of float type (the others are int64 flags).
FLOAT_QUALITY_KEYS = tuple(k for k in QUALITY_KEYS if "motion" in k or k == "success_fraction")
_RUN_KEYS = QUALITY_KEYS[:-1]  # what one simulation run gives; success_fraction combines runs


def _angle(qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
    """Rotation angle (rad) between quaternions ``(N, 4)`` (x, y, z, w)."""
    dot = np.abs(np.sum(qa * qb, axis=1))
    return 2.0 * np.arccos(np.clip(dot, 0.0, 1.0))


def _origin(x: np.ndarray, q: np.ndarray, com: np.ndarray) -> np.ndarray:
    """Object frame origins ``(N, 3)`` from COM positions ``x`` ``(N, 3)`` and orientations ``q`` ``(N, 4)``
    (x, y, z, w); a non-finite orientation counts as identity (its grasp is flagged non-finite anyway)."""
    good = np.isfinite(q).all(axis=1) & (np.linalg.norm(q, axis=1) > 0)
    q = np.where(good[:, None], q, [0.0, 0.0, 0.0, 1.0])
    return x - Rotation.from_quat(q).apply(com)


def _selection_box(gripper: Gripper, config: ShakeConfig) -> tuple[np.ndarray, np.ndarray]:
    """``(3,)`` lower and upper corners (gripper frame, m) of the box whose cloud points a grasp simulates:
    the open fingers' region grown by ``config.reach``, and down to the palm."""
    lo = np.array([-gripper.max_aperture / 2 - gripper.finger_size[0], -gripper.finger_size[1] / 2, gripper.finger_z[0]]) - config.reach
    hi = np.array([gripper.max_aperture / 2 + gripper.finger_size[0], gripper.finger_size[1] / 2, gripper.finger_z[1]]) + config.reach
    lo[2] = float(gripper.palm_boxes[:, 0, 2].min())
    return lo, hi


def _select_points(
    cloud: np.ndarray, body, T_g_o: np.ndarray, gripper: Gripper, config: ShakeConfig, area: float
) -> tuple:
    """Per environment, the cloud points that can reach the fingers: those within ``config.reach`` of the
    finger region (gripper frame, at the start), at most ``config.points`` of them, evenly thinned (every
    ``ceil(n / points)``-th in index order). Two kernel launches over the environments on the current Warp
    device (count, then list); one host synchronisation, for the counts.

    Args:
        cloud: ``(M, 3)`` surface points, object frame (m).
        body: Warp ``(M,)`` vec3: the same points relative to the centre of mass (m).
        T_g_o: ``(N, 4, 4)`` object to gripper frame, one per environment.

    Returns:
        ``env_points`` (Warp ``(N, P)`` int indices into ``cloud``, -1 padded), ``(N,)`` counts, ``(N,)`` the
        surface area one point stands for in each environment (m^2), and ``radius`` (Warp ``(N,)``: the
        farthest listed point's distance from the centre of mass, m).
    """
    import warp as wp

    from labels import _region_kernels

    lo, hi = _selection_box(gripper, config)
    n = len(T_g_o)
    cloud_wp = wp.array(np.asarray(cloud, np.float64), dtype=wp.vec3d)
    T_wp = wp.array(np.ascontiguousarray(T_g_o, np.float64), dtype=wp.mat44d)
    region = (wp.vec3d(*lo), wp.vec3d(*hi))
    counts = wp.zeros(n, dtype=int)
    wp.launch(_region_kernels.count_region_points, dim=n, inputs=[cloud_wp, T_wp, *region, counts])
    found = counts.numpy().astype(np.int64)
    # thin each environment on its own, so results do not depend on how grasps are batched
    stride = np.maximum(1, -(-found // config.points))
    kept = -(-found // stride)
    env_points = wp.full((n, max(1, int(kept.max(initial=0)))), -1, dtype=int)
    radius = wp.zeros(n, dtype=float)
    wp.launch(_region_kernels.list_region_points, dim=n, inputs=[cloud_wp, body, T_wp, *region, wp.array(stride.astype(np.int32), dtype=int), env_points, radius])
    return env_points, kept.astype(np.int32), (area / len(cloud)) * stride.astype(np.float32), radius


@dataclass(frozen=True)
class _Object:
    """The object as one simulation batch takes it: plain arrays, so it crosses process boundaries.

    Attributes:
        vertices: ``(V, 3)`` float64, object frame (m).
        faces: ``(F, 3)`` int64.
        mass: kg.
        com: ``(3,)`` centre of mass, object frame (m).
        inertia: ``(3, 3)`` about the centre of mass, object frame (kg m^2).
        friction: Coulomb coefficient.
    """

    vertices: np.ndarray
    faces: np.ndarray
    mass: float
    com: np.ndarray
    inertia: np.ndarray
    friction: float

    @classmethod
    def of(cls, asset) -> _Object:
        """From an asset (its ``work_mesh``, a large mesh's decimated copy, where it has one)."""
        mesh = getattr(asset, "work_mesh", asset.mesh)
        return cls(
            np.asarray(mesh.vertices, dtype=np.float64),
            np.asarray(mesh.faces, dtype=np.int64),
            float(asset.mass),
            np.asarray(asset.com, dtype=np.float64),
            np.asarray(asset.inertia, dtype=np.float64),
            float(asset.friction),
        )


@dataclass
class _Batch:
    """One batch of environments built on a Warp device: the step kernel's arguments, the state arrays by
    name with their initial values, the number of steps, and the object's start (``(N, 3)`` centre of mass and
    ``(N, 4)`` orientation, x y z w, gripper frame)."""

    args: list
    arrays: dict
    initial: dict
    n_end: int
    x0: np.ndarray
    q0: np.ndarray


def _schedule(config: ShakeConfig, gripper: Gripper, grip: float, dt: float):
    """The closing and shaking schedule as the kernel's struct: step indices of each phase's end."""
    from sim import _kernels

    n_close = int(round(config.close_time(gripper.max_aperture) / dt))
    n_shake = n_close + int(round(config.settle_time / dt))
    n_rot = n_shake + int(round(config.shake_time / dt))
    n_shake_end = n_rot + int(round(config.shake_time / dt))
    n_end = n_shake_end + int(round(config.hold_time / dt))  # the hand holds still from the shake's end on
    schedule = _kernels.Schedule()
    schedule.force_threshold, schedule.close_speed, schedule.dt = float(grip), float(config.close_speed), float(dt)
    schedule.n_close, schedule.n_shake, schedule.n_rot, schedule.n_end = n_close, n_shake, n_rot, n_end
    schedule.n_shake_end = n_shake_end
    schedule.n_squeeze = n_end if config.squeeze == "motor" else n_close
    schedule.amp, schedule.freq = float(config.shake_amplitude), float(config.shake_frequency)
    schedule.rot_amp = float(config.rotation_amplitude)
    return schedule


def _hand_body_contact(obj: _Object, config: ShakeConfig, gripper: Gripper, k_point: float, c_point: float, dt: float) -> tuple:
    """The kernel's constant structs: the hand's geometry, the object's body and the contact model."""
    import warp as wp

    from sim import _kernels

    hand = _kernels.Hand()
    hand.palm_lo, hand.palm_hi = wp.vec3(*gripper.palm_boxes[0, 0]), wp.vec3(*gripper.palm_boxes[0, 1])
    hand.finger_size = wp.vec3(*gripper.finger_size)
    hand.finger_z = wp.vec2(gripper.finger_z[0], gripper.finger_z[1] - config.finger_tip_inset)
    hand.open_width = float(gripper.max_aperture)
    hand.pivot = wp.vec3(0.0, 0.0, gripper.tcp_depth if config.rotation_pivot is None else config.rotation_pivot)
    hand.mass = hand.inertia = hand.drive_k = hand.drive_c = hand.drive_k_rot = hand.drive_c_rot = 0.0
    if config.hand_mass is not None:  # a dynamic hand on a spring-damper drive
        omega = 2 * np.pi * config.hand_drive_frequency
        m, inertia, zeta = float(config.hand_mass), float(config.hand_inertia), float(config.hand_drive_damping)
        hand.mass, hand.inertia = m, inertia
        hand.drive_k, hand.drive_c = m * omega**2, 2 * zeta * m * omega
        hand.drive_k_rot, hand.drive_c_rot = inertia * omega**2, 2 * zeta * inertia * omega
    body = _kernels.Body()
    body.mass = float(obj.mass)
    body.inertia_body = wp.mat33(*np.asarray(obj.inertia, dtype=np.float32).reshape(-1))
    body.inertia_body_inv = wp.mat33(*np.linalg.inv(obj.inertia).astype(np.float32).reshape(-1))
    body.mu = float(obj.friction if config.contact_friction is None else config.contact_friction) * config.friction_scale
    contact = _kernels.Contact()
    contact.k_point, contact.c_point = float(k_point), float(c_point)
    contact.friction_k = float(k_point * config.friction_stiffness_ratio)
    contact.friction_c = float(c_point * config.friction_stiffness_ratio)
    contact.touch, contact.margin = float(config.touch_distance), float(config.finger_margin)
    contact.edge_radius, contact.skip = float(config.finger_edge_radius), float(config.skip_distance)
    contact.torsion = -1.0 if config.torsion_length is None else float(config.torsion_length)
    # the cosine above which the object's normal is used; -2 (never): the box face's
    contact.object_normal = float(np.cos(config.object_normal_max_tilt)) if config.contact_normal == "object" else -2.0
    contact.creep = 1.0 if config.friction_creep_time is None else float(np.exp(-dt / config.friction_creep_time))
    contact.creep_power = float(config.friction_creep_power)
    contact.rolling = -1.0 if config.rolling_friction is None else float(config.rolling_friction)
    contact.twisting = -1.0 if config.torsional_friction is None else float(config.torsional_friction)
    return hand, body, contact


def _build(obj: _Object, T_object_gripper: np.ndarray, config: ShakeConfig, gripper: Gripper) -> _Batch:
    """Everything one batch needs, on the current Warp device: the surface cloud and each environment's
    points, the state at the start, the structs. ``T_object_gripper``: ``(N, 4, 4)``."""
    import trimesh
    import warp as wp

    from sim import _kernels

    n = len(T_object_gripper)
    mesh = trimesh.Trimesh(obj.vertices, obj.faces, process=False)
    pts, faces = sample_surface(mesh, config.cloud_points, np.random.default_rng(config.seed))
    T_g_o = np.linalg.inv(T_object_gripper)
    x0 = (T_g_o[:, :3, :3] @ obj.com + T_g_o[:, :3, 3]).astype(np.float32)
    q0 = Rotation.from_matrix(T_g_o[:, :3, :3]).as_quat().astype(np.float32)  # x, y, z, w
    points = wp.array((pts - obj.com).astype(np.float32), dtype=wp.vec3)  # relative to the centre of mass
    env_points_wp, env_counts, area_per_point, radius = _select_points(pts, points, T_g_o, gripper, config, float(mesh.area))
    half = gripper.max_aperture / 2
    # the state's initial values, in one place: the arrays are made from them and reset to them; a shape
    # stands for zeros, made and reset on the device (no host array, no copy)
    initial = {
        "x": (x0, wp.vec3), "q": (q0, wp.quat), "v": (n, wp.vec3), "w": (n, wp.vec3),
        "fingers": (np.full((n, 2), half, np.float32), wp.vec2), "finger_force": (n, wp.vec2),
        "step_index": (n, int), "anchors": (env_points_wp.shape, wp.vec3),
        "closed_x": (x0, wp.vec3), "closed_q": (q0, wp.quat), "touches": (n, wp.vec2),
        "started": (n, int), "bad": (n, int),
        "near": (env_points_wp.shape, int), "near_count": (np.full(n, -1, np.int32), int),
        "scan_x": (n, wp.vec3), "scan_q": (np.tile(np.float32([0, 0, 0, 1]), (n, 1)), wp.quat),
        "scan_s": (n, wp.vec2),
        "hand_x": (n, wp.vec3), "hand_q": (np.tile(np.float32([0, 0, 0, 1]), (n, 1)), wp.quat),
        "hand_u": (n, wp.vec3), "hand_w": (n, wp.vec3),
    }
    st = {k: wp.array(a, dtype=d) if isinstance(a, np.ndarray) else wp.zeros(a, dtype=d) for k, (a, d) in initial.items()}
    grip, k_point, c_point, dt = config.contact(obj.mass)
    schedule = _schedule(config, gripper, grip, dt)
    # the translation's direction per environment, gripper frame: the approach axis, or the object frame's z
    # axis at the start (where the object frame is the world's, as in ACRONYM's FleX runs: world vertical)
    axis = np.tile(np.float32([0, 0, 1]), (n, 1)) if config.shake_axis == "approach" else T_g_o[:, :3, 2].astype(np.float32)
    schedule.shake_axis = wp.array(axis, dtype=wp.vec3)
    # gravity along the object frame's -z at the start (world down where the object stands in the world's frame)
    schedule.gravity = wp.array((-config.gravity * T_g_o[:, :3, 2]).astype(np.float32), dtype=wp.vec3)
    hand, body, contact = _hand_body_contact(obj, config, gripper, k_point, c_point, dt)
    # k_point, c_point: stiffness and damping of a point that stands for the whole reference patch; each
    # environment scales them by the patch fraction its points stand for
    cloud = _kernels.Cloud()
    cloud.points, cloud.env_points, cloud.env_counts = points, env_points_wp, wp.array(env_counts, dtype=int)
    cloud.normals = wp.array(np.asarray(mesh.face_normals, np.float32)[faces], dtype=wp.vec3)
    cloud.env_share = wp.array((area_per_point / config.contact_area).astype(np.float32), dtype=float)
    cloud.body_radius = radius
    state = _kernels.State()
    for k in ("x", "q", "v", "w", "fingers", "finger_force", "step_index", "anchors", "near", "near_count", "scan_x", "scan_q", "scan_s", "hand_x", "hand_q", "hand_u", "hand_w"):
        setattr(state, k, st[k])
    records = _kernels.Records()
    records.pose_closed_x, records.pose_closed_q, records.touches = st["closed_x"], st["closed_q"], st["touches"]
    records.started_in_collision, records.non_finite = st["started"], st["bad"]
    return _Batch([hand, body, contact, schedule, cloud, state, records], st, initial, schedule.n_end, x0, q0)


def _simulate(batch: _Batch) -> None:
    """Run every step of a batch on its device: one launch per step, captured as one CUDA graph on CUDA."""
    import warp as wp

    from sim import _kernels

    n = len(batch.x0)
    launch = lambda: wp.launch(_kernels.step, dim=n, inputs=batch.args)  # noqa: E731
    # one step to compile and load the kernel (a CUDA graph cannot capture module loading), then back to
    # the initial state; CPU runs take the same path, so the reset is exercised by every test
    launch()
    for k, (a, _) in batch.initial.items():
        if isinstance(a, np.ndarray):
            batch.arrays[k].assign(a)
        else:
            batch.arrays[k].zero_()
    if wp.get_device().is_cuda:
        with wp.ScopedCapture() as capture:
            for _ in range(batch.n_end):
                launch()
        wp.capture_launch(capture.graph)
    else:
        # the launch recorded once: each step then costs about 3.5 us of Python instead of 12 (its structs
        # are packed once), a few per cent of a small batch's steps
        step = wp.launch(_kernels.step, dim=n, inputs=batch.args, record_cmd=True)
        for _ in range(batch.n_end):
            step.launch()
    wp.synchronize()


def _qualities(batch: _Batch, obj: _Object, config: ShakeConfig) -> dict[str, np.ndarray]:
    """One run's quality arrays (``(N,)`` each, :data:`_RUN_KEYS`) from a simulated batch's end state."""
    st = batch.arrays
    xe, qe = st["x"].numpy(), st["q"].numpy()
    if config.hand_mass is not None:  # a dynamic hand ends where its drive has it: the pose relative to it
        to_hand = Rotation.from_quat(st["hand_q"].numpy()).inv()
        xe = to_hand.apply(xe - st["hand_x"].numpy())
        qe = (to_hand * Rotation.from_quat(qe)).as_quat()
    xc, qc = st["closed_x"].numpy(), st["closed_q"].numpy()
    tch = st["touches"].numpy()
    opening = st["fingers"].numpy().sum(axis=1)
    non_finite = st["bad"].numpy().astype(bool) | ~np.isfinite(xe).all(axis=1)
    if config.success_test == "opening":  # FleX's: the object still holds the fingers apart
        held = (opening > config.success_min_opening) & ~non_finite
    else:  # ACRONYM's: the object still touches both fingers
        held = (tch[:, 0] > 0) & (tch[:, 1] > 0) & ~non_finite
    # linear motion of the object frame's origin (the pose ACRONYM stores), not of the centre of mass
    x0, xc, xe = _origin(batch.x0, batch.q0, obj.com), _origin(xc, qc, obj.com), _origin(xe, qe, obj.com)
    return {
        "object_in_gripper": held.astype(np.int64),
        "object_motion_during_closing_linear": np.linalg.norm(xc - x0, axis=1).astype(np.float64),
        "object_motion_during_closing_angular": _angle(qc, batch.q0).astype(np.float64),
        "object_motion_during_shaking_linear": np.where(non_finite, np.inf, np.linalg.norm(xe - xc, axis=1)).astype(np.float64),
        "object_motion_during_shaking_angular": np.where(non_finite, np.inf, _angle(qe, qc)).astype(np.float64),
        "started_in_collision": st["started"].numpy().astype(np.int64),
        "non_finite": non_finite.astype(np.int64),
    }


def _run(obj: _Object, T_object_gripper: np.ndarray, config: ShakeConfig, gripper: Gripper, device: str) -> dict[str, np.ndarray]:
    """One batch on one device, in this process: build, simulate, read the qualities."""
    import warp as wp

    init_warp()
    with wp.ScopedDevice(device):
        batch = _build(obj, T_object_gripper, config, gripper)
        _simulate(batch)
        return _qualities(batch, obj, config)


def _check_gripper(gripper: Gripper) -> None:
    """Refuse a gripper the simulator cannot model: it has one palm box and two box fingers."""
    if len(gripper.palm_boxes) != 1:
        raise ValueError(
            f"gripper {gripper.name!r}: the shake simulator models one palm box, this gripper has "
            f"{len(gripper.palm_boxes)} (merge them into one enclosing box for simulation)"
        )


def check_device(device: str) -> None:
    """Raise a clear ValueError for a device name Warp cannot run here, before any work starts."""
    if not re.fullmatch(r"cpu|cuda(:\d+)?", device):
        raise ValueError(f"device must be 'cpu', 'cuda' or 'cuda:N', got {device!r}")
    if device.startswith("cuda"):
        wp = init_warp()
        count = wp.get_cuda_device_count()
        index = int(device.partition(":")[2] or 0)
        if index >= count:
            found = f"{count} CUDA device(s)" if count else "no CUDA device (no driver or GPU)"
            raise ValueError(f"device {device!r}: Warp finds {found} on this machine; use device 'cpu'")


def shake(
    asset,
    grasps: GraspSet | np.ndarray,
    *,
    config: ShakeConfig = ShakeConfig(),
    device: str = "cpu",
    gripper: Gripper | None = None,
    workers: int | None = None,
    batch: int = 512,
    progress: Callable[[int], None] | None = None,
) -> dict[str, np.ndarray]:
    """Label grasps by simulation.

    Args:
        asset: the object: anything with ``mesh`` (trimesh, object frame, m; its ``work_mesh`` instead where
            it has one, e.g. a large mesh's decimated copy), ``mass`` (kg), ``com``
            ``(3,)``, ``inertia`` ``(3, 3)`` about the COM (kg m^2) and ``friction`` (e.g. ``scenegen.ObjectAsset``).
        grasps: a :class:`labels.GraspSet` or ``(N, 4, 4)`` ``T_object_gripper``.
        config: simulation parameters.
        device: ``"cpu"`` or a CUDA device (``"cuda"``, ``"cuda:0"``).
        gripper: the gripper (default Panda): its palm box, finger boxes, aperture and tcp depth; one with
            several palm boxes is refused (ValueError).
        workers: CPU processes (default: one per core); ignored on CUDA.
        batch: grasps per kernel batch on CPU (per process task).
        progress: called with the number of grasps done.

    Returns:
        Quality arrays, each ``(N,)``: ``success_fraction`` (float64), the fraction of the grasp's runs in
        which the object was held (``trial_variation="cloud"``, the default: the grasp on up to ``trials``
        samplings of the surface, the runs stopping once the label is decided or the first run held firmly,
        ``config.firm_hold_rotation``; ``"pose"``: the grasp as given and ``trials - 1`` slightly perturbed
        copies); ``object_in_gripper`` (int64 0/1), 1 where the object was held in at least
        ``config.success_threshold`` of ``trials`` runs or firmly in the first; and, of the first run (the grasp
        as given), the object's motion relative to the hand during closing and shaking,
        linear (m) and angular (rad), ``started_in_collision`` and ``non_finite`` (int64 flags; a
        non-finite grasp is a failure with infinite shaking motion).
    """
    check_device(device)
    T = grasps.transforms if isinstance(grasps, GraspSet) else np.asarray(grasps, dtype=np.float64).reshape(-1, 4, 4)
    gripper = gripper or panda()
    _check_gripper(gripper)
    n = len(T)
    if n == 0:
        return {k: np.zeros(0, np.float64 if k in FLOAT_QUALITY_KEYS else np.int64) for k in QUALITY_KEYS}
    k_trials = config.trials
    # the label: held in at least success_threshold of the runs (2 of 3 with 3 runs), never a non-finite grasp
    need = int(np.ceil(config.success_threshold * k_trials - 1e-9))
    if k_trials > 1 and config.trial_variation == "cloud":
        return _cloud_vote(asset, T, config, gripper, device, workers, batch, progress, need)
    if k_trials > 1:  # trial 0 is the grasp as given, the others perturbed around it
        T = np.concatenate([T] + [T @ _perturbation(T, config, t) for t in range(1, k_trials)])
        if progress:
            outer = progress
            progress = lambda done: outer(done // k_trials)  # noqa: E731
    out = _run_all(asset, T, config, gripper, device, workers, batch, progress)
    held = out["object_in_gripper"].reshape(k_trials, n)
    out = {k: v[:n] for k, v in out.items()}  # trial 0, the grasp as given: its motions and flags
    out["success_fraction"] = held.mean(axis=0)
    out["object_in_gripper"] = ((held.sum(axis=0) >= need) & (out["non_finite"] == 0)).astype(np.int64)
    return out


def _cloud_vote(asset, T, config: ShakeConfig, gripper: Gripper, device, workers, batch, progress, need: int) -> dict[str, np.ndarray]:
    """``trial_variation="cloud"``: run ``t`` labels the grasps on the surface sampled with ``seed + t``, and only
    those whose vote is still open: a grasp held ``need`` times, or that can no longer be, is decided, so later
    runs could not change its label (with 3 runs and 2 of 3, the third runs only where the first two disagree);
    so is a firm hold in the first run (:func:`_firm_holds`), whose label is "held".
    ``success_fraction`` is the fraction of the runs a grasp had; the motions and flags are the first run's."""
    n, k_trials = len(T), config.trials
    held = np.zeros(n, np.int64)
    runs = np.zeros(n, np.int64)
    firm = np.zeros(n, bool)
    out: dict[str, np.ndarray] = {}
    for t in range(k_trials):
        open_ = np.flatnonzero((held < need) & (held + (k_trials - t) >= need) & ~firm)
        if len(open_) == 0:
            break
        step = None if progress is None else (lambda done, t=t, m=len(open_): progress(min(n, n * t // k_trials + done * n // (m * k_trials))))
        r = _run_all(asset, T[open_], replace(config, seed=config.seed + t), gripper, device, workers, batch, step)
        if t == 0:
            out = r
            firm = _firm_holds(r, config)
        held[open_] += r["object_in_gripper"]
        runs[open_] += 1
    out["success_fraction"] = held / np.maximum(runs, 1)
    out["object_in_gripper"] = (((held >= need) | firm) & (out["non_finite"] == 0)).astype(np.int64)
    if progress:
        progress(n)
    return out


def _firm_holds(run: dict[str, np.ndarray], config: ShakeConfig) -> np.ndarray:
    """``(N,)`` bool: the grasps one run held firmly, the object turning less than ``config.firm_hold_rotation``
    (rad) and moving less than ``config.firm_hold_translation`` (m) relative to the hand while shaken; all False
    where ``firm_hold_rotation`` is None."""
    if config.firm_hold_rotation is None:
        return np.zeros(len(run["object_in_gripper"]), bool)
    return (
        (run["object_in_gripper"] > 0)
        & (run["non_finite"] == 0)
        & (run["object_motion_during_shaking_angular"] < config.firm_hold_rotation)
        & (run["object_motion_during_shaking_linear"] < config.firm_hold_translation)
    )


#: Perturbations are looked up in a table of this many draws per trial, by a hash of the grasp's pose.
_TABLE_SIZE = 1 << 16


def _pose_hash(T: np.ndarray) -> np.ndarray:
    """``(N,)`` uint64 hash of each ``(4, 4)`` float64 pose's bytes in ``T`` ``(N, 4, 4)``: splitmix64's
    finaliser applied word by word, vectorised over the grasps (NumPy has no vectorised hash of rows)."""
    words = np.ascontiguousarray(T, dtype=np.float64).reshape(len(T), 16).view(np.uint64)
    h = np.full(len(T), 0x9E3779B97F4A7C15, dtype=np.uint64)
    for j in range(16):  # uint64 arithmetic wraps, as the hash wants
        h = h ^ words[:, j]
        h = (h ^ (h >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        h = (h ^ (h >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        h = h ^ (h >> np.uint64(31))
    return h


def _perturbation(T: np.ndarray, config: ShakeConfig, trial: int) -> np.ndarray:
    """``(N, 4, 4)`` small rigid motions in each gripper frame for one trial: rotation vector and translation
    drawn normal with ``config.trial_rotation_sigma`` (rad) and ``config.trial_position_sigma`` (m) per axis.
    The draws come from one Generator seeded by the seed and the trial (a table of ``_TABLE_SIZE`` rows of six);
    each grasp takes the row its pose hashes to, so a grasp's perturbation does not depend on which other
    grasps are labelled with it or in which chunk (two grasps of 2000 share a row about 30 times)."""
    table = np.random.default_rng([config.seed, trial]).standard_normal((_TABLE_SIZE, 6))
    draws = table[(_pose_hash(T) >> np.uint64(48)).astype(np.int64)]  # the hash's high bits mix best
    out = np.tile(np.eye(4), (len(T), 1, 1))
    out[:, :3, :3] = Rotation.from_rotvec(draws[:, :3] * config.trial_rotation_sigma).as_matrix()
    out[:, :3, 3] = draws[:, 3:] * config.trial_position_sigma
    return out


#: the fewest grasps worth a CPU process of their own (a worker first imports Warp and loads the kernels)
_MIN_PART = 64
#: CPU process pools by size, kept across calls (a vote's runs and a file's chunks reuse the started workers)
_POOLS: dict[int, ProcessPoolExecutor] = {}


def _pool(workers: int) -> ProcessPoolExecutor:
    """The kept pool of ``workers`` spawned processes; each ends when this process does, however it ends (a
    killed labelling run leaves no workers)."""
    pool = _POOLS.get(workers)
    if pool is None:
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"), initializer=watch_parent, initargs=(os.getpid(),))
        _POOLS[workers] = pool
    return pool


def _run_all(asset, T, config, gripper, device, workers, batch, progress) -> dict[str, np.ndarray]:
    """One simulation run of every grasp in ``T``: one batch on CUDA; on CPU, parts of at most ``batch`` grasps,
    and at least one per worker where each gets ``_MIN_PART`` grasps, run over processes (in this one where
    there is a single part or worker). A grasp's outcome does not depend on its part."""
    n = len(T)
    obj = _Object.of(asset)
    if not device.startswith("cpu"):
        out = _run(obj, T, config, gripper, device)
        if progress:
            progress(n)
        return out
    workers = workers or os.cpu_count() or 1
    n_parts = max(-(-n // batch), min(workers, -(-n // _MIN_PART)))
    chunks = np.array_split(T, n_parts)
    parts = []
    if workers == 1 or n_parts == 1:
        for c in chunks:
            parts.append(_run(obj, c, config, gripper, "cpu"))
            if progress:
                progress(sum(len(p["object_in_gripper"]) for p in parts))
    else:
        size = min(workers, n_parts)
        futures = [_pool(size).submit(_run, obj, c, config, gripper, "cpu") for c in chunks]
        try:
            for f in futures:
                parts.append(f.result())
                if progress:
                    progress(sum(len(p["object_in_gripper"]) for p in parts))
        except BaseException as e:
            for f in futures:  # the kept pool must not go on with this call's remaining parts
                f.cancel()
            if isinstance(e, BrokenProcessPool):  # a worker died: the next call starts a fresh pool
                _POOLS.pop(size, None)
            raise
    return {k: np.concatenate([p[k] for p in parts]) for k in _RUN_KEYS}
