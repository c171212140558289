"""Warp kernels of the shake simulator: one thread per environment (grasp), one launch per step.

Frame: the gripper's initial frame (ACRONYM convention: z approach, x closing). The hand is kinematic
(on its scheduled pose), or a rigid body held to that pose by a spring-damper drive (``Hand.mass`` > 0); the two fingers are velocity-controlled prismatic joints along x; the object is a free rigid body whose
surface is a set of points. Contact: penalty normal force with damping and spring-Coulomb friction
between object points and the hand's boxes (the palm's sharp, the fingers' with rounded edges).
"""

from __future__ import annotations

import warp as wp

wp.set_module_options({"enable_backward": False})  # no gradients needed: compiles faster

TWO_PI = 6.283185307179586


@wp.func
def box_penetration(p: wp.vec3, lo: wp.vec3, hi: wp.vec3, margin: float):
    """Depth of ``p`` inside the box grown by ``margin`` (< 0 outside) and the outward normal of the nearest face."""
    d0 = p[0] - (lo[0] - margin)
    d1 = (hi[0] + margin) - p[0]
    d2 = p[1] - (lo[1] - margin)
    d3 = (hi[1] + margin) - p[1]
    d4 = p[2] - (lo[2] - margin)
    d5 = (hi[2] + margin) - p[2]
    depth = d0
    n = wp.vec3(-1.0, 0.0, 0.0)
    if d1 < depth:
        depth = d1
        n = wp.vec3(1.0, 0.0, 0.0)
    if d2 < depth:
        depth = d2
        n = wp.vec3(0.0, -1.0, 0.0)
    if d3 < depth:
        depth = d3
        n = wp.vec3(0.0, 1.0, 0.0)
    if d4 < depth:
        depth = d4
        n = wp.vec3(0.0, 0.0, -1.0)
    if d5 < depth:
        depth = d5
        n = wp.vec3(0.0, 0.0, 1.0)
    return depth, n


@wp.func
def rounded_box_penetration(p: wp.vec3, lo: wp.vec3, hi: wp.vec3, radius: float, margin: float):
    """Like :func:`box_penetration` for the box with edges and corners rounded by ``radius`` (the box
    shrunk by ``radius``, swept by a sphere of ``radius``): depth (< 0 outside) and outward normal."""
    r = wp.vec3(radius, radius, radius)
    ilo = lo + r
    ihi = hi - r
    c = wp.vec3(wp.clamp(p[0], ilo[0], ihi[0]), wp.clamp(p[1], ilo[1], ihi[1]), wp.clamp(p[2], ilo[2], ihi[2]))
    d = p - c
    dist = wp.length(d)
    if dist > 1.0e-9:
        return radius + margin - dist, d / dist
    depth, n = box_penetration(p, ilo, ihi, 0.0)
    return depth + radius + margin, n


@wp.func
def envelope(s: float, duration: float):
    """Window of a shake phase at time ``s`` into it, and its time derivative: ``sin^2(pi s / duration)``,
    zero with zero slope at both ends, so the hand starts and stops each phase without a jolt whatever the
    frequency and duration."""
    a = 3.141592653589793 * s / duration
    return wp.sin(a) * wp.sin(a), (3.141592653589793 / duration) * wp.sin(2.0 * a)


@wp.func
def hand_pose(t: float, t_shake: float, t_rot: float, t_end: float, amp: float, freq: float, rot_amp: float, pivot: wp.vec3, axis: wp.vec3):
    """Hand rotation, translation, linear velocity (at the origin) and angular velocity at time t; the
    translation phase runs along the unit vector ``axis`` (gripper frame)."""
    q = wp.quat_identity()
    x = wp.vec3(0.0, 0.0, 0.0)
    v = wp.vec3(0.0, 0.0, 0.0)
    w = wp.vec3(0.0, 0.0, 0.0)
    om = TWO_PI * freq
    if t >= t_shake and t < t_rot:
        s = t - t_shake
        e, de = envelope(s, t_rot - t_shake)
        x = axis * (amp * wp.sin(om * s) * e)
        v = axis * (amp * (om * wp.cos(om * s) * e + wp.sin(om * s) * de))
    if t >= t_rot:
        s = wp.min(t, t_end) - t_rot
        e, de = envelope(s, t_end - t_rot)
        theta = rot_amp * wp.sin(om * s) * e
        q = wp.quat_from_axis_angle(wp.vec3(1.0, 0.0, 0.0), theta)
        w = wp.vec3(rot_amp * (om * wp.cos(om * s) * e + wp.sin(om * s) * de), 0.0, 0.0)
        # rotation about the pivot: x = pivot - R pivot; velocity of the frame origin = w x (0 - pivot)
        x = pivot - wp.quat_rotate(q, pivot)
        v = wp.cross(w, -pivot)
    return q, x, v, w


@wp.func
def _inside_grown(p: wp.vec3, lo: wp.vec3, hi: wp.vec3, grow: float):
    """Whether ``p`` lies in the box ``[lo, hi]`` grown by ``grow`` on every side."""
    return p[0] >= lo[0] - grow and p[0] <= hi[0] + grow and p[1] >= lo[1] - grow and p[1] <= hi[1] + grow and p[2] >= lo[2] - grow and p[2] <= hi[2] + grow


@wp.func
def _near_any(p: wp.vec3, a_lo: wp.vec3, a_hi: wp.vec3, b_lo: wp.vec3, b_hi: wp.vec3, c_lo: wp.vec3, c_hi: wp.vec3, grow: float):
    """Whether ``p`` lies in any of the three boxes grown by ``grow``."""
    return _inside_grown(p, a_lo, a_hi, grow) or _inside_grown(p, b_lo, b_hi, grow) or _inside_grown(p, c_lo, c_hi, grow)


@wp.struct
class Hand:
    """The hand, gripper frame (m): palm box, finger box size (thickness, width, length) and z range,
    the fully open finger gap, and the shake's rotation pivot (the grasp centre). A dynamic hand: its mass
    (kg; 0: kinematic) and moment of inertia about its origin (kg m^2), and its drive's linear stiffness (N/m)
    and damping (N s/m) and angular stiffness (N m/rad) and damping (N m s/rad)."""

    palm_lo: wp.vec3
    palm_hi: wp.vec3
    finger_size: wp.vec3
    finger_z: wp.vec2
    open_width: float
    pivot: wp.vec3
    mass: float
    inertia: float
    drive_k: float
    drive_c: float
    drive_k_rot: float
    drive_c_rot: float


@wp.struct
class Body:
    """The object: mass (kg), inertia about the centre of mass in its frame (kg m^2) and its inverse,
    Coulomb friction coefficient."""

    mass: float
    inertia_body: wp.mat33
    inertia_body_inv: wp.mat33
    mu: float


@wp.struct
class Contact:
    """Contact model: normal stiffness (N/m) and damping (N s/m) of one point's patch, the friction
    spring's, the touch distance (m), the finger margin (m) and edge radius (m), the distance beyond which
    a point is skipped (m), the torsion length (m; < 0: off): a finger's friction torque about its pad's
    normal is capped at ``mu * normal force * torsion``, and the cosine above which a point's force follows the
    object's surface normal rather than the box face's (< -1: never); the creep factor per step and its power;
    the rolling and torsional friction coefficients (m; < 0: off): see :func:`angular_friction`."""

    k_point: float
    c_point: float
    friction_k: float
    friction_c: float
    touch: float
    margin: float
    edge_radius: float
    skip: float
    torsion: float
    object_normal: float
    creep: float
    creep_power: float
    rolling: float
    twisting: float


@wp.struct
class Schedule:
    """Closing and shaking: the grip force threshold (N) and closing speed (m/s), the step (s), the step
    index until which the finger drives push (the end of closing, or of the run for motors that keep
    squeezing), the step indices where closing, settling, the linear shake, the rotation and the run (after
    the hold, ``ShakeConfig.hold_time``) end, and the shake's amplitude (m),
    frequency (Hz) and rotation amplitude (rad); per environment (E,), the translation's direction (a unit vector,
    gripper frame), and the acceleration of gravity from the end of closing (m/s^2, gripper frame)."""

    force_threshold: float
    close_speed: float
    dt: float
    n_squeeze: int
    n_close: int
    n_shake: int
    n_rot: int
    n_shake_end: int
    n_end: int
    amp: float
    freq: float
    rot_amp: float
    shake_axis: wp.array(dtype=wp.vec3)
    gravity: wp.array(dtype=wp.vec3)


@wp.struct
class Cloud:
    """The object's surface points (relative to the centre of mass, object frame), per environment the
    indices of the points it simulates (E, P) and their count (E,), the patch share of one point (E,), and
    each environment's body radius (E,) (m)."""

    points: wp.array(dtype=wp.vec3)
    normals: wp.array(dtype=wp.vec3)
    env_points: wp.array2d(dtype=int)
    env_counts: wp.array(dtype=int)
    env_share: wp.array(dtype=float)
    body_radius: wp.array(dtype=float)


@wp.struct
class State:
    """Per environment (E,): the object's pose, velocity and angular velocity, the two finger positions
    and forces, the step index, friction anchors and near-point lists (E, P), the scan state, and a dynamic
    hand's pose, its origin's velocity and its angular velocity."""

    x: wp.array(dtype=wp.vec3)
    q: wp.array(dtype=wp.quat)
    v: wp.array(dtype=wp.vec3)
    w: wp.array(dtype=wp.vec3)
    fingers: wp.array(dtype=wp.vec2)
    finger_force: wp.array(dtype=wp.vec2)
    step_index: wp.array(dtype=int)
    anchors: wp.array2d(dtype=wp.vec3)
    near: wp.array2d(dtype=int)
    near_count: wp.array(dtype=int)
    scan_x: wp.array(dtype=wp.vec3)
    scan_q: wp.array(dtype=wp.quat)
    scan_s: wp.array(dtype=wp.vec2)
    hand_x: wp.array(dtype=wp.vec3)
    hand_q: wp.array(dtype=wp.quat)
    hand_u: wp.array(dtype=wp.vec3)
    hand_w: wp.array(dtype=wp.vec3)


@wp.struct
class Records:
    """Per environment (E,): the object's pose when closed, which fingers touch it, whether it started in
    collision, whether its state went non-finite."""

    pose_closed_x: wp.array(dtype=wp.vec3)
    pose_closed_q: wp.array(dtype=wp.quat)
    touches: wp.array(dtype=wp.vec2)
    started_in_collision: wp.array(dtype=int)
    non_finite: wp.array(dtype=int)


@wp.func
def finger_drive(schedule: Schedule, k: int, s: wp.vec2, ff: wp.vec2):
    """The fingers' velocities (m/s, < 0 closing) at step ``k``: each closes at the closing speed while its
    force ``ff`` is below the threshold and it is not fully closed (``s``: each finger's distance from the
    centre line). A finger never opens (FleX's ratchet). With motors that keep squeezing (``n_squeeze`` =
    ``n_end``) the drive stays on through the shake, so a finger follows an object that moves."""
    ds = wp.vec2(0.0, 0.0)
    if k < schedule.n_squeeze:
        if ff[0] < schedule.force_threshold and s[0] > 0.0:
            ds = wp.vec2(-schedule.close_speed, ds[1])
        if ff[1] < schedule.force_threshold and s[1] > 0.0:
            ds = wp.vec2(ds[0], -schedule.close_speed)
    return ds


@wp.func
def scan_is_due(state: State, cloud: Cloud, e: int, s: wp.vec2, to_hand_origin: wp.vec3, qh: wp.quat, skip: float):
    """Whether environment ``e`` must scan all its points (1) or only those listed near the hand at its last
    scan (0). Exact: the last scan listed every point within ``skip`` of the hand's boxes; until the object has
    moved ``skip`` relative to the hand (a bound: the centre of mass's travel + the rotation angle x the
    farthest point's radius + the fingers' travel), no other point can touch."""
    nc = state.near_count[e]
    if nc < 0:
        return 1
    dq = qh * wp.quat_inverse(state.scan_q[e])
    ang = 2.0 * wp.asin(wp.min(wp.length(wp.vec3(dq[0], dq[1], dq[2])), 1.0))
    s_scan = state.scan_s[e]
    travel = wp.max(wp.abs(s[0] - s_scan[0]), wp.abs(s[1] - s_scan[1]))
    bound = wp.length(to_hand_origin - state.scan_x[e]) + ang * cloud.body_radius[e] + travel
    if bound < skip - 1.0e-5:
        return 0
    return 1


@wp.func
def spring_coulomb(u: wp.vec3, n: wp.vec3, vt: wp.vec3, fn: float, kf: float, cf: float, mu: float, dt: float):
    """Spring-Coulomb friction of one point: its tangential spring ``u`` (world, m) stretches with the sliding
    velocity ``vt`` and the force is capped at the friction cone ``mu * fn`` (slip). Returns the friction force
    (N) and the spring's new extension."""
    u = u - wp.dot(u, n) * n + vt * dt
    ft = -kf * u - cf * vt
    ftn = wp.length(ft)
    cap = mu * fn
    if ftn > cap:
        ft = ft * (cap / ftn)
        u = -(ft + cf * vt) / kf
    return ft, u


@wp.func
def torsion_excess(fn: float, fn_moment: wp.vec3, ft: wp.vec3, ft_moment: wp.vec3, axis: wp.vec3, length: float):
    """The part of one finger's friction torque about its pad normal ``axis`` (through the patch's centre of
    pressure) beyond ``length * fn``, as a torque vector (N m): what a contact with torsional friction of that
    length cannot carry. ``fn_moment`` is the sum of each point's normal force times its offset from the centre
    of mass, ``ft`` and ``ft_moment`` the friction force and its moment about the centre of mass."""
    if fn <= 0.0:
        return wp.vec3(0.0, 0.0, 0.0)
    centre = fn_moment / fn
    tau = wp.dot(ft_moment - wp.cross(centre, ft), axis)
    cap = length * fn
    return (tau - wp.clamp(tau, -cap, cap)) * axis


@wp.func
def contact_forces(
    hand: Hand, body: Body, contact: Contact, cloud: Cloud, state: State, e: int,
    hq: wp.quat, hx: wp.vec3, hv: wp.vec3, hw: wp.vec3, s: wp.vec2, ds: wp.vec2,
    xe: wp.vec3, qe: wp.quat, ve: wp.vec3, we: wp.vec3, dt: float,
):
    """The hand's contact on the object of environment ``e`` in the state given (hand pose and velocity, finger
    positions ``s`` and velocities ``ds``, the object's pose and velocity): the total force (N) and torque about
    the centre of mass (N m), world frame; each finger's normal force along x (N); whether each finger touches;
    whether any point penetrates. Updates the points' friction springs and, on a full scan, the near list."""
    hq_inv = wp.quat_inverse(hq)
    share = cloud.env_share[e]
    kp = contact.k_point * share
    cp = contact.c_point * share
    kf = contact.friction_k * share
    cf = contact.friction_c * share
    force = wp.vec3(0.0, 0.0, 0.0)
    torque = wp.vec3(0.0, 0.0, 0.0)
    fr = float(0.0)
    fl = float(0.0)
    tr = int(0)
    tl = int(0)
    collided = int(0)
    margin = contact.margin
    touch = contact.touch
    th = hand.finger_size[0]
    hw_y = 0.5 * hand.finger_size[1]
    r_lo = wp.vec3(s[0] - margin, -hw_y, hand.finger_z[0])
    r_hi = wp.vec3(s[0] + th, hw_y, hand.finger_z[1])
    l_lo = wp.vec3(-s[1] - th, -hw_y, hand.finger_z[0])
    l_hi = wp.vec3(-s[1] + margin, hw_y, hand.finger_z[1])
    # object frame -> world and -> hand frame as matrices: two matrix-vector products per point
    rot = wp.quat_to_matrix(qe)
    to_hand = wp.quat_to_matrix(hq_inv) * rot
    to_hand_origin = wp.quat_rotate(hq_inv, xe - hx)
    qh = hq_inv * qe
    full = scan_is_due(state, cloud, e, s, to_hand_origin, qh, contact.skip)
    count = cloud.env_counts[e]
    if full == 0:
        count = state.near_count[e]
    grow = touch + contact.skip
    listed = int(0)
    capped = contact.torsion >= 0.0
    # per finger (right, left): normal force (N), its moment about the centre of mass (N m), friction force (N)
    # and friction moment (N m), for the torsion cap
    fn_r = float(0.0)
    fn_l = float(0.0)
    c_r = wp.vec3(0.0, 0.0, 0.0)
    c_l = wp.vec3(0.0, 0.0, 0.0)
    ft_r = wp.vec3(0.0, 0.0, 0.0)
    ft_l = wp.vec3(0.0, 0.0, 0.0)
    mt_r = wp.vec3(0.0, 0.0, 0.0)
    mt_l = wp.vec3(0.0, 0.0, 0.0)
    for i in range(count):
        j = i
        if full == 0:
            j = state.near[e, i]
        pj = cloud.env_points[e, j]
        bj = cloud.points[pj]
        ph = to_hand * bj + to_hand_origin  # point in the hand frame
        if full != 0 and _near_any(ph, hand.palm_lo, hand.palm_hi, r_lo, r_hi, l_lo, l_hi, grow):
            state.near[e, listed] = j
            listed = listed + 1
        u = state.anchors[e, j]  # the point's static-friction spring extension (world frame)
        in_contact = int(0)
        for b in range(3):
            lo = hand.palm_lo
            hi = hand.palm_hi
            fvel = float(0.0)
            if b == 1:
                lo = r_lo
                hi = r_hi
                fvel = ds[0]
            if b == 2:
                lo = l_lo
                hi = l_hi
                fvel = -ds[1]
            # cheap rejection: a point outside the box grown by the touch distance touches nothing
            # (the rounded finger lies inside its box), so skip the distance computation
            if not _inside_grown(ph, lo, hi, touch):
                continue
            depth = float(0.0)
            nh = wp.vec3(0.0, 0.0, 0.0)
            if b == 0:
                depth, nh = box_penetration(ph, lo, hi, touch)
            else:
                depth, nh = rounded_box_penetration(ph, lo, hi, contact.edge_radius, touch)
            if depth <= 0.0:
                continue
            if b == 1:
                tr = 1
            if b == 2:
                tl = 1
            depth = depth - touch
            if depth <= 0.0:
                continue
            collided = 1
            r = rot * bj  # world offset from the centre of mass: only a point in contact needs it
            p = xe + r
            n = wp.quat_rotate(hq, nh)
            if contact.object_normal > -1.5:  # the object's surface normal where it is near the box face's
                no = -(rot * cloud.normals[pj])  # into the object, world frame
                if wp.dot(no, n) > contact.object_normal:
                    n = no
            v_box = hv + wp.cross(hw, p) + wp.quat_rotate(hq, wp.vec3(fvel, 0.0, 0.0))
            v_rel = ve + wp.cross(we, r) - v_box
            vn = wp.dot(v_rel, n)
            fn = wp.max(kp * depth - cp * vn, 0.0)
            vt = v_rel - vn * n
            f = fn * n
            if in_contact == 0:  # one friction spring per point, on its first contact
                in_contact = 1
                relax = contact.creep
                if contact.creep_power > 0.0 and relax < 1.0:  # the creep grows with the load's share of the cone
                    load = wp.min(kf * wp.length(u) / wp.max(body.mu * fn, 1.0e-12), 1.0)
                    relax = wp.exp(wp.log(relax) * wp.pow(load, contact.creep_power))
                ft, u = spring_coulomb(u * relax, n, vt, fn, kf, cf, body.mu, dt)
                f = f + ft
                if capped and b == 1:
                    ft_r = ft_r + ft
                    mt_r = mt_r + wp.cross(r, ft)
                if capped and b == 2:
                    ft_l = ft_l + ft
                    mt_l = mt_l + wp.cross(r, ft)
            force = force + f
            torque = torque + wp.cross(r, f)
            if b == 1:
                fr = fr + fn * wp.abs(nh[0])
            if b == 2:
                fl = fl + fn * wp.abs(nh[0])
            if capped and b == 1:
                fn_r = fn_r + fn
                c_r = c_r + fn * r
            if capped and b == 2:
                fn_l = fn_l + fn
                c_l = c_l + fn * r
        if in_contact != 0:
            state.anchors[e, j] = u
        elif u[0] != 0.0 or u[1] != 0.0 or u[2] != 0.0:
            state.anchors[e, j] = wp.vec3(0.0, 0.0, 0.0)  # contact lost: the spring relaxes
    if capped:
        axis = wp.quat_rotate(hq, wp.vec3(1.0, 0.0, 0.0))
        torque = torque - torsion_excess(fn_r, c_r, ft_r, mt_r, axis, body.mu * contact.torsion)
        torque = torque - torsion_excess(fn_l, c_l, ft_l, mt_l, axis, body.mu * contact.torsion)
    if full != 0:
        state.near_count[e] = listed
        state.scan_x[e] = to_hand_origin
        state.scan_q[e] = qh
        state.scan_s[e] = s
    return force, torque, fr, fl, tr, tl, collided


@wp.func
def angular_friction(body: Body, contact: Contact, qe: wp.quat, we: wp.vec3, hq: wp.quat, hw: wp.vec3, torque: wp.vec3, load: float, dt: float):
    """The rolling and torsional friction torque on the object (N m, world frame): the torque that, with the
    other torques on it (``torque``), would stop its rotation relative to the hand within the step, capped
    about the pads' normal (gripper x) at ``contact.twisting * load`` and in the pads' plane (gripper y, z)
    at ``contact.rolling * load``, where ``load`` is the fingers' summed normal force (N); a coefficient < 0
    contributes nothing."""
    rot = wp.quat_to_matrix(qe)
    inertia = rot * body.inertia_body * wp.transpose(rot)
    need = wp.quat_rotate_inv(hq, -(inertia * (we - hw)) * (1.0 / dt) - torque)  # hand frame
    tx = float(0.0)
    if contact.twisting > 0.0:
        cap = contact.twisting * load
        tx = wp.clamp(need[0], -cap, cap)
    ty = float(0.0)
    tz = float(0.0)
    if contact.rolling > 0.0:
        cap = contact.rolling * load
        m = wp.sqrt(need[1] * need[1] + need[2] * need[2])
        scale = float(1.0)
        if m > cap:
            scale = cap / m
        ty = need[1] * scale
        tz = need[2] * scale
    return wp.quat_rotate(hq, wp.vec3(tx, ty, tz))


@wp.func
def integrate(body: Body, xe: wp.vec3, qe: wp.quat, ve: wp.vec3, we: wp.vec3, force: wp.vec3, torque: wp.vec3, dt: float):
    """One semi-implicit Euler step of the free object (world inertia from the body inertia, gyroscopic term
    included): the new position, orientation, velocity and angular velocity."""
    ve = ve + force * (dt / body.mass)
    wb = wp.quat_rotate_inv(qe, we)
    tb = wp.quat_rotate_inv(qe, torque)
    wb = wb + body.inertia_body_inv * (tb - wp.cross(wb, body.inertia_body * wb)) * dt
    we = wp.quat_rotate(qe, wb)
    xe = xe + ve * dt
    qe = wp.normalize(qe + wp.quat(we[0], we[1], we[2], 0.0) * qe * (0.5 * dt))
    return xe, qe, ve, we


@wp.func
def rotation_vector(q: wp.quat):
    """The rotation vector (axis x angle, rad) of the unit quaternion ``q``, the shorter way round."""
    v = wp.vec3(q[0], q[1], q[2])
    c = q[3]
    if c < 0.0:
        v = -v
        c = -c
    sn = wp.length(v)
    if sn < 1.0e-12:
        return 2.0 * v
    return v * (2.0 * wp.atan2(sn, c) / sn)


@wp.func
def drive_hand(hand: Hand, hx: wp.vec3, hq: wp.quat, hu: wp.vec3, hw: wp.vec3, tq: wp.quat, tx: wp.vec3, tv: wp.vec3, tw: wp.vec3,
               xe: wp.vec3, force: wp.vec3, torque: wp.vec3, dt: float):
    """One semi-implicit Euler step of a dynamic hand (origin ``hx``, rotation ``hq``, the origin's velocity
    ``hu``, angular velocity ``hw``): the reaction of the contact ``force`` and ``torque`` (on the object, about
    its centre of mass ``xe``), and the drive towards the scheduled pose ``tq, tx`` moving at ``tv`` (at the
    world origin) and ``tw``. Returns the new pose and velocities."""
    f = -force + hand.drive_k * (tx - hx) + hand.drive_c * (tv + wp.cross(tw, tx) - hu)
    t = -(torque + wp.cross(xe - hx, force))
    t = t + hand.drive_k_rot * rotation_vector(tq * wp.quat_inverse(hq)) + hand.drive_c_rot * (tw - hw)
    hu = hu + f * (dt / hand.mass)
    hw = hw + t * (dt / hand.inertia)
    hx = hx + hu * dt
    hq = wp.normalize(hq + wp.quat(hw[0], hw[1], hw[2], 0.0) * hq * (0.5 * dt))
    return hx, hq, hu, hw


@wp.kernel
def step(hand: Hand, body: Body, contact: Contact, schedule: Schedule, cloud: Cloud, state: State, records: Records):
    """One time step of every environment (one thread each): the hand's pose, the finger drive, the contact
    forces, the object's integration, the records. The structs hold everything it reads and writes."""
    e = wp.tid()
    k = state.step_index[e]
    if k >= schedule.n_end or records.non_finite[e] != 0:
        return
    dt = schedule.dt
    t = float(k) * dt
    tq, tx, tv, tw = hand_pose(
        t, float(schedule.n_shake) * dt, float(schedule.n_rot) * dt, float(schedule.n_shake_end) * dt,
        schedule.amp, schedule.freq, schedule.rot_amp, hand.pivot, schedule.shake_axis[e],
    )
    hq = tq
    hx = tx
    hv = tv
    hw = tw
    hu = wp.vec3(0.0, 0.0, 0.0)
    if hand.mass > 0.0:  # a dynamic hand: where the drive and the contacts have taken it
        hq = state.hand_q[e]
        hx = state.hand_x[e]
        hu = state.hand_u[e]
        hw = state.hand_w[e]
        hv = hu - wp.cross(hw, hx)  # the velocity of its point at the world origin, as hand_pose gives it
    s = state.fingers[e]
    ds = finger_drive(schedule, k, s, state.finger_force[e])
    xe = state.x[e]
    qe = state.q[e]
    ve = state.v[e]
    we = state.w[e]
    force, torque, fr, fl, tr, tl, collided = contact_forces(hand, body, contact, cloud, state, e, hq, hx, hv, hw, s, ds, xe, qe, ve, we, dt)
    # rolling and torsional friction on top of the patch's (off by default); the hand feels its reaction too
    if (contact.rolling > 0.0 or contact.twisting > 0.0) and fr + fl > 0.0:
        torque = torque + angular_friction(body, contact, qe, we, hq, hw, torque, fr + fl, dt)
    if hand.mass > 0.0:
        hx, hq, hu, hw = drive_hand(hand, hx, hq, hu, hw, tq, tx, tv, tw, xe, force, torque, dt)
        state.hand_x[e] = hx
        state.hand_q[e] = hq
        state.hand_u[e] = hu
        state.hand_w[e] = hw
    if k >= schedule.n_close:
        force = force + schedule.gravity[e] * body.mass
    if k == 0 and collided != 0:
        records.started_in_collision[e] = 1
    xe, qe, ve, we = integrate(body, xe, qe, ve, we, force, torque, dt)
    s = wp.vec2(wp.max(s[0] + ds[0] * dt, 0.0), wp.max(s[1] + ds[1] * dt, 0.0))
    if not (wp.isfinite(xe) and wp.isfinite(ve) and wp.isfinite(we) and wp.isfinite(qe)):
        records.non_finite[e] = 1
    state.x[e] = xe
    state.q[e] = qe
    state.v[e] = ve
    state.w[e] = we
    state.fingers[e] = s
    state.finger_force[e] = wp.vec2(fr, fl)
    records.touches[e] = wp.vec2(float(tr), float(tl))
    if k + 1 == schedule.n_close:
        # the object's pose in the hand frame at the end of closing (a kinematic hand is still at rest here)
        if hand.mass > 0.0:
            hq_inv = wp.quat_inverse(hq)
            records.pose_closed_x[e] = wp.quat_rotate(hq_inv, xe - hx)
            records.pose_closed_q[e] = hq_inv * qe
        else:
            records.pose_closed_x[e] = xe
            records.pose_closed_q[e] = qe
    state.step_index[e] = k + 1
