"""The shake simulator's parameters: one record, every field documented, with defaults."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Literal

import numpy as np

__all__ = ["ADDED_FIELDS", "ShakeConfig"]

#: ``ShakeConfig`` fields added after configurations began to be recorded (calibration models' ``sim_config``,
#: the benchmarks' caches), each with the value that a record made before the field existed stands for
ADDED_FIELDS = {"rotation_pivot": None, "shake_axis": "approach", "gravity": 0.0, "torsion_length": None, "contact_normal": "hand",
                "hand_mass": None, "friction_creep_time": None, "friction_creep_power": 0.0,
                "friction_scale": 1.0, "rolling_friction": None, "torsional_friction": None, "hold_time": 0.0,
                "trial_variation": "pose", "firm_hold_rotation": None}


#: fields checked otherwise than "> 0" in ``ShakeConfig.__post_init__``: not numbers, or any sign
_NOT_POSITIVE = ("seed", "trial_variation", "finger_tip_inset", "finger_margin", "finger_edge_radius", "squeeze", "success_test", "rotation_pivot",
                 "shake_axis", "contact_normal")
#: fields that must be finite and >= 0, with the unit their error names
_NON_NEGATIVE = {"gravity": " (m/s^2)", "hold_time": " (s)", "friction_creep_power": "", "hand_drive_damping": ""}
#: lengths that may be off (None), else finite and >= 0 (m)
_OPTIONAL_LENGTHS = ("torsion_length", "rolling_friction", "torsional_friction")
#: fields that may be off (None), else > 0
_OPTIONAL = ("grip_force", "contact_friction", "hand_mass", "friction_creep_time", "firm_hold_rotation")


@dataclass(frozen=True)
class ShakeConfig:
    """Parameters of the shake simulation (SI units).

    The schedule: closing for ``close_margin * (max_aperture / 2) / close_speed`` (time for a finger to
    close fully, with a margin), ``settle_time`` holding still, ``shake_time`` of oscillation along the
    approach axis (gripper z), then ``shake_time`` of rotation about an axis parallel to the finger joints
    (gripper x) through the hand's origin (``rotation_pivot``), then ``hold_time`` holding still. The finger
    drive stays on throughout (``squeeze``).

    Attributes:
        dt: the longest time step (s); stiff contacts on light objects take shorter ones
            (``max_contact_phase``).
        close_margin: closing lasts this many times the time a finger needs to close fully (default 1.0
            since 2026-12-21, 1.25 before: the drive stays on after closing, so a finger still short of a
            thin object goes on closing).
        settle_time: hold after closing, before the shake (s).
        shake_time: duration of each of the two shake phases (s).
        hold_time: hold after the shake, the hand still and the fingers driven as in the shake (``squeeze``),
            before the success test (s; default 0: the test follows the shake). FleX's Grasping scene waits 150
            frames after its shake (``waitNumFrames``, 2.5 s at its 1/60 s frame), so an object left moving or
            creeping by the shake has time to leave. Fit half, 100 grasps per file, one run: 0.5 / 1 / 2.5 s give
            0.881 / 0.874 / 0.855 against 0.887 without, at 35 / 29 / 18 against 56 grasps/s (``docs/sim.md``).
        close_speed: finger speed of the velocity controller while closing (m/s, per finger). Default 0.03 since
            the twelfth session, with the other constants searched together; 0.05 from the ninth (0.2 before; FleX's
            Grasping scene: 0.02): closing slowly, the first finger pushes the
            object across and the squeeze builds while the friction creeps, so the object slides and turns while
            closing about as much as FleX's do (median 0.29 rad and 18 mm on the fit half, FleX 0.33 rad and 21 mm;
            at 0.2 m/s 0.21 rad and 11 mm), and a grasp the squeeze pushes out is lost (``docs/sim.md``, "Slow
            closing and FleX's gentle shake").
        grip_acceleration: with ``grip_force`` None, a finger's grip is ``mass * grip_acceleration`` (N per
            kg): the grip scales with the object's mass (the default until 2026-12-20, with 30 m/s^2).
        grip_force: the grip in newtons (default 1 N since 2026-12-20), the same for every object, as a real
            gripper's force limit (and FleX's Grasping demo, whose fingers are driven to a limit in newtons):
            a heavy object's inertia then loads the grip more than a light one's. With the drive kept on
            (``squeeze="motor"``) and the object's contact normals it agrees with FleX better than the
            mass-scaled grip, in one run better than that grip with a 3-run vote (``docs/sim.md``, "The
            drive kept on at 1 N").
        max_grip_acceleration: with ``grip_force`` set, the cap of ``grip_force / mass`` (m/s^2): an object
            lighter than ``grip_force / max_grip_acceleration`` is squeezed with ``mass * max_grip_acceleration``.
            The contact's stiffness, and so the number of time steps, grows with the grip per kilogram; the cap
            bounds that work. It is not free of effect. With a 2 N grip a cap of 300 instead of 1000 lost knife
            grasps FleX holds (fit-half accuracy 0.946 instead of 0.966, one run, an older model). With today's
            1 N the cap of 300 (default since the seventeenth session; 1000 before) scores the calibration set's
            knives (0.7-3.3 g) a little better on both halves (fit 0.957 against 0.953, check 0.928 against
            0.924, 300 grasps per file with the vote) at 1.04-1.32 times the speed (``docs/sim.md``, "A gentler grip
            on light objects").
        shake_amplitude: peak amplitude of the translation along the approach axis (m): the hand follows
            ``amplitude * sin(2 pi f s) * sin^2(pi s / shake_time)``, so it starts and ends each phase at
            rest (no jolt, whatever the frequency). Default 3.2 mm at 2 Hz since the twelfth session (the
            constants searched together), 0.64 of FleX's shake's peak acceleration (0.79 m/s^2, its +-2 cm at
            1 Hz); 5 mm, FleX's peak, from the ninth session (3 cm at 3 Hz before). A shake this gentle loosens
            little: what loses grasps is the squeeze held over time (``docs/sim.md``).
        shake_frequency: frequency of both shake motions (Hz).
        rotation_amplitude: peak amplitude of the rotation about the finger-joint axis (rad), with the
            same window. Default 0.031 rad at 2 Hz since the twelfth session, 0.64 of FleX's peak angular
            acceleration (7.7 rad/s^2, its +-pi/16 at 1 Hz); 0.049 rad, FleX's peak, from the ninth session
            (0.5 rad at 3 Hz before).
        contact_depth: penetration (m) at which a contact patch of ``contact_area`` carries the grip force
            (default 0.1 mm since the twelfth session, 0.1875 mm before, which gave a contact frequency of
            400 rad/s at the default grip acceleration; a stiffer contact creeps less for a given creep time):
            each surface point carries stiffness ``grip / contact_depth * a / contact_area`` (``grip`` the
            force the fingers stop at, ``a`` the surface area per point), so stiffness does not depend on the
            number of points, and a grip sinks the fingers in by about the same depth on every object.
        contact_area: the contact patch area the depth refers to (m^2).
        max_contact_phase: the time step is at most this over the contact's natural frequency
            ``sqrt(grip / (mass * contact_depth))`` (explicit integration stays stable and accurate), and at
            most ``dt``. Default 0.6 since the twelfth session (0.4 before): the same agreement with FleX (fit
            half 0.880 against 0.881 at 0.5), 1.2 times the speed.
        contact_damping: damping ratio of the penalty contact (default 0.25 since the twelfth session, 0.5
            before).
        friction_stiffness_ratio: spring-Coulomb friction: each contact point carries a tangential spring
            (stiffness and damping this ratio times the normal ones) that sticks until its force reaches
            ``mu * f_n``, then slides on the friction cone.
        finger_tip_inset: the fingers' contact pads end this far short of the fingertips (m): the real
            Panda fingertip is rounded and tapered, so the last millimetres of the box model hold nothing.
        finger_margin: collision thickness added to the fingers' inner faces (m), like a particle
            simulator's collision distance: an object that nearly fills the aperture starts in contact.
        finger_edge_radius: the finger boxes' edges and corners are rounded by this radius (m). With
            2 mm the flat part of the Panda box finger is +-8.6 mm wide, as the real finger's pad is
            (flat to +-8.5-9 mm near the tip, then it drops away; ACRONYM's collision mesh).
        touch_distance: a finger touches the object if an object point is within this distance of it (m).
        skip_distance: speed only, labels unchanged: a point farther than this from every box of the hand
            (grown by ``touch_distance``) is skipped until the object has moved this far relative to the
            hand, when the points are scanned again (m).
        trials: runs per grasp (see ``trial_variation``); ``success_fraction`` is the fraction held. Default 3
            since the sixteenth session, on three samplings of the surface: one run's label depends on where the
            surface points fall (two samplings agree on 0.89-0.92 of the grasps), and their vote agrees with
            FleX better than any one of them (``docs/sim.md``, "The vote over surface samplings"). 1 from
            2026-12-20 until then (a vote over perturbed poses agreed no better than one run).
        success_threshold: ``object_in_gripper`` is 1 when at least this fraction of the runs held the object
            (and the grasp as given stayed finite): with 3 runs, 2 of 3 (against FleX the same agreement as 4 of
            5 at 1.5 times the speed, ``docs/sim.md``). With ``trials = 1`` it is the single run's outcome.
        trial_variation: what differs between the runs of a grasp. ``"pose"``: the grasp as given, then copies
            moved by ``trial_position_sigma`` and ``trial_rotation_sigma``. ``"cloud"``: the same pose each time,
            with the object's surface points sampled afresh for run ``t`` (seed ``seed + t``), so the vote
            averages how the surface is discretised and leaves the grasp where it is (the default). Runs stop
            where the label is decided: with 3 runs and 2 of 3, the third is made only where the first two
            disagree.
        firm_hold_rotation: with ``trial_variation="cloud"``, a first run that held the object while it turned
            less than this (rad) and moved less than ``firm_hold_translation`` relative to the hand during the
            shake decides the grasp alone: no further runs are made for it (``success_fraction`` 1 of 1). A
            second sampling flips only 1-2 % of such firm holds, against 3 % of all holds and 10 % of drops, so
            this changes 0.5 % of the vote's labels and saves a fifth of its runs (``docs/sim.md``, "Firm
            holds end the vote"). None: every grasp gets the full vote. Default 0.1 since the seventeenth
            session (None before).
        firm_hold_translation: the firm hold's bound on the object's linear motion during the shake (m).
        trial_position_sigma: standard deviation of the perturbation's translation per axis (m).
        trial_rotation_sigma: standard deviation of the perturbation's rotation vector per axis (rad).
        cloud_points: surface points sampled on the object (area-weighted).
        points: at most this many of them per grasp: those near the fingers and palm at the start.
        reach: how far outside the finger region (gripper frame) points are kept (m).
        seed: seed of the surface point sampling.
        squeeze: the finger drive after closing. ``"motor"`` (default since 2026-12-20): FleX's Grasping
            scene: the velocity target stays on through lift and shake under the force limit, so a finger
            keeps pressing with the grip force and follows an object that moves (it never reopens either
            way: FleX moves each finger joint's upper limit to its position, a ratchet). ``"until_grip"``
            (the default until then): a finger stops where its force first reaches the grip and holds there
            through the shake.
        success_test: ``"touch"`` (default, ACRONYM's paper: the object still touches both fingers) or
            ``"opening"`` (FleX's Grasping scene: the fingers are still held apart by more than
            ``success_min_opening``; meaningful with ``squeeze="motor"``, whose fingers close on an
            object that escaped).
        success_min_opening: the opening test's threshold between the inner finger faces (m). FleX's scene
            used 2 cm between its Yumi finger bodies; between the Panda's pads a 2 cm test would fail every
            knife, which FleX holds 0.9-0.99 of, so the default is 1 mm.
        contact_friction: if set, the Coulomb coefficient of every finger and palm contact instead of the
            object's friction (FleX's scene: 1.0 on the object, 7.0 on the gripper's shapes).
        rotation_pivot: where the rotation phase's axis (parallel to gripper x) crosses the approach axis,
            as a distance from the hand frame's origin along it (m); None: the grasp centre
            (``Gripper.tcp_depth``, the default until 2026-12-21). Default 0 since then: FleX's Grasping scene
            rotates the hand's base joint about its own origin, so the object swings on an arc about an axis
            behind the palm.
        shake_axis: the translation phase's direction: ``"approach"`` (default, ACRONYM's paper: along the
            gripper's approach axis) or ``"object_z"``: along the object frame's z axis, world vertical where
            the object stands in the world's frame (FleX's Grasping scene shakes along world vertical).
        gravity: acceleration of gravity from the end of closing on (m/s^2, along the object frame's -z at the
            start); 0 (default): none, as ACRONYM's paper says.
        torsion_length: if set, each finger's friction torque about its pad's normal (through the patch's
            centre of pressure) is capped at ``mu * normal force * torsion_length`` (m), as a solver with
            point contacts and a torsional friction coefficient carries it; None (default): the patch's points
            carry it, each with its own Coulomb friction.
        rolling_friction, torsional_friction: if set (m), a friction torque on the object at the fingers, on top
            of what the patch's points carry: it opposes the object's rotation relative to the hand about the
            axes in the pads' plane (rolling: gripper y and z) and about the pads' normal (torsion: gripper x),
            up to the coefficient times the fingers' summed normal force, as a solver's torsional and rolling
            friction coefficients (MuJoCo's, in metres) carry it at point contacts. FleX's Grasping scene sets
            0.5 for both on every shape, in its own units. None (default): none.
        contact_normal: the direction of each surface point's normal force. ``"object"`` (default since
            2026-12-20): minus the object's surface normal at the point (its mesh face's), where that lies within
            ``object_normal_max_tilt`` of the outward normal of the hand box's nearest face, else that face's
            normal: as a contact between a shape and a triangle mesh that takes the triangle's normal, so a
            pad pressing on a curved or faceted surface away from where it is parallel to the pad pushes the
            object sideways, out of the grasp. ``"hand"`` (the default until then): always the box face's
            normal (a flat pad pushes along its own normal). Against FleX (check half, 200 grasps per file,
            the vote): 0.765 against 0.737 (``docs/sim.md``, "Contact normals").
        object_normal_max_tilt: with ``contact_normal="object"``, the largest angle between the object's
            surface normal and the box face's normal at which the object's is used (rad; default 40 degrees
            since the thirteenth session, 52 in the twelfth, 60 before):
            a face turned further (a rim's top, a blade's edge) is pushed along the box face's normal.
        hand_mass: None (default): the hand is kinematic, exactly on its scheduled pose. If set, the hand
            (palm and fingers, one rigid body with its centre of mass at the hand frame's origin) is a
            dynamic body of this mass (kg), pushed by the contacts and held to its scheduled pose by a
            linear and an angular spring-damper drive: FleX's Grasping scene makes the gripper's base a
            dynamic body held to its target by a fixed joint (compliance 0, damping 10) and multiplies the
            gripper bodies' masses by 10 (the Panda's hand and fingers, 0.73 + 2 x 0.015 kg, x 10: 7.6 kg).
        hand_inertia: with ``hand_mass``: the hand's moment of inertia about each axis through its origin
            (kg m^2; FleX's scene sets the gripper bodies' inertia to 10 kg m^2).
        hand_drive_frequency: with ``hand_mass``: the drive's natural frequency (Hz), linear and angular; a
            stiff stand-in for FleX's rigid joint (compliance 0), which the time step bounds.
        hand_drive_damping: with ``hand_mass``: the drive's damping ratio (1: critical).
        friction_creep_time: each contact point's static-friction spring relaxes towards zero with this time
            constant (s), so a contact under a steady tangential load creeps at ``load / (stiffness x time)``
            instead of sticking for good: as an iterative solver's static friction (FleX's) gives way slowly
            under a sustained load. A patch's stiffness grows with its area, so a small patch on a curved
            surface (a mug's body across the pads) creeps out where a flat face (a blade) barely moves. Default
            0.04 s at the full cone since the twelfth session, with ``friction_creep_power`` 0.4, the stiffer
            contact and the slower closing (check half 0.838 against 0.820: ``docs/sim.md``, "The constants
            searched together"); 0.1 s from the ninth session (2026-12-21), with the slow closing and the gentle
            shake: the squeeze held for 1.85 s then loses about as many grasps as FleX's 8 s do (against FleX,
            check half, 300 grasps per file, one run: 0.820 against the eighth session's 0.800; ``docs/sim.md``,
            "Slow closing and FleX's gentle shake"); 0.3 s with the fast closing and brisk shake before it (0.800 against 0.776 without
            creep; "Friction creep"); None: no creep (the default until the eighth session).
        friction_creep_power: if > 0, the creep's rate grows with the load's share of the friction cone, ``s =
            |spring force| / (mu f_n)``, as ``s ** power``: each step the spring relaxes by ``exp(-dt / time * s **
            power)``, so a contact loaded near its cone (a curved surface squeezed off its widest line) creeps out
            fast and one loaded lightly (a blade held on its edges, where nothing pushes sideways until it tilts)
            holds. Default 0.4 since the twelfth session, found with the other constants (0 before: the same rate
            at any load). Earlier, alone with 2 and 0.02 s: fit half 0.864 against the default's 0.862, check half
            0.820 against 0.820 (300 grasps per file; ``docs/sim.md``).
        friction_scale: every hand contact's Coulomb coefficient is the object's friction (or
            ``contact_friction``) times this (default 0.75 since the twelfth session, found with the other
            constants; 1 before): less than the nominal coefficient, as an iterative solver's friction that has
            not converged holds less than its cone. The object's own friction still counts.
    """

    dt: float = 1e-3
    close_margin: float = 1.0
    settle_time: float = 0.05
    shake_time: float = 0.5
    hold_time: float = 0.0
    close_speed: float = 0.03
    grip_acceleration: float = 30.0
    grip_force: float | None = 1.0
    max_grip_acceleration: float = 300.0
    shake_amplitude: float = 0.0032
    shake_frequency: float = 2.0
    rotation_amplitude: float = 0.031
    contact_depth: float = 1e-4
    contact_area: float = 1e-3
    max_contact_phase: float = 0.6
    contact_damping: float = 0.25
    friction_stiffness_ratio: float = 0.5
    finger_tip_inset: float = 0.0
    finger_margin: float = 0.0
    finger_edge_radius: float = 0.002
    touch_distance: float = 0.001
    skip_distance: float = 0.003
    trials: int = 3
    success_threshold: float = 0.66
    trial_variation: Literal["pose", "cloud"] = "cloud"
    firm_hold_rotation: float | None = 0.1
    firm_hold_translation: float = 0.01
    trial_position_sigma: float = 0.001
    trial_rotation_sigma: float = 0.01
    cloud_points: int = 20000
    points: int = 768
    reach: float = 0.03
    seed: int = 0
    squeeze: Literal["until_grip", "motor"] = "motor"
    success_test: Literal["touch", "opening"] = "touch"
    success_min_opening: float = 0.001
    contact_friction: float | None = None
    rotation_pivot: float | None = 0.0
    shake_axis: Literal["approach", "object_z"] = "approach"
    gravity: float = 0.0
    torsion_length: float | None = None
    contact_normal: Literal["hand", "object"] = "object"
    object_normal_max_tilt: float = float(np.radians(40.0))
    hand_mass: float | None = None
    hand_inertia: float = 10.0
    hand_drive_frequency: float = 50.0
    hand_drive_damping: float = 1.0
    friction_creep_time: float | None = 0.04
    friction_creep_power: float = 0.4
    friction_scale: float = 0.75
    rolling_friction: float | None = None
    torsional_friction: float | None = None

    def __post_init__(self) -> None:
        if self.squeeze not in ("until_grip", "motor"):
            raise ValueError(f"ShakeConfig.squeeze must be 'until_grip' or 'motor', got {self.squeeze!r}")
        if self.shake_axis not in ("approach", "object_z"):
            raise ValueError(f"ShakeConfig.shake_axis must be 'approach' or 'object_z', got {self.shake_axis!r}")
        if self.contact_normal not in ("hand", "object"):
            raise ValueError(f"ShakeConfig.contact_normal must be 'hand' or 'object', got {self.contact_normal!r}")
        if not (0 < self.object_normal_max_tilt < np.pi / 2):
            raise ValueError(f"ShakeConfig.object_normal_max_tilt must be in (0, pi/2) rad, got {self.object_normal_max_tilt}")
        if self.trial_variation not in ("pose", "cloud"):
            raise ValueError(f"ShakeConfig.trial_variation must be 'pose' or 'cloud', got {self.trial_variation!r}")
        if self.success_test not in ("touch", "opening"):
            raise ValueError(f"ShakeConfig.success_test must be 'touch' or 'opening', got {self.success_test!r}")
        for k, v in asdict(self).items():
            if k in _NOT_POSITIVE or k in _NON_NEGATIVE or k in _OPTIONAL_LENGTHS or (k in _OPTIONAL and v is None):
                continue
            if not (v > 0):
                raise ValueError(f"ShakeConfig.{k} must be > 0, got {v}")
        for k, unit in _NON_NEGATIVE.items():
            v = getattr(self, k)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"ShakeConfig.{k} must be >= 0{unit}, got {v}")
        for k in _OPTIONAL_LENGTHS:  # lengths that may be off
            v = getattr(self, k)
            if v is not None and not (np.isfinite(v) and v >= 0):
                raise ValueError(f"ShakeConfig.{k} must be None or >= 0 (m), got {v}")
        for k in ("hand_mass", "hand_inertia", "hand_drive_frequency"):
            v = getattr(self, k)
            if v is not None and not np.isfinite(v):
                raise ValueError(f"ShakeConfig.{k} must be finite, got {v}")
        if not self.success_threshold <= 1:
            raise ValueError(f"ShakeConfig.success_threshold must be in (0, 1], got {self.success_threshold}")
        if int(self.trials) != self.trials:
            raise ValueError(f"ShakeConfig.trials must be a whole number, got {self.trials}")
        object.__setattr__(self, "trials", int(self.trials))  # 5.0 or numpy's 5 -> 5

    @classmethod
    def flex(cls, **overrides) -> ShakeConfig:
        """FleX's Grasping scene's protocol, as far as this model goes (``docs/sim.md``, "FleX's protocol"):

        - fingers closing at 0.02 m/s (the scene's ``gripperSqueezeSpeed``) under a 10 N drive limit
          (``forceLimitInNewton``) that stays on through the shake (``squeeze="motor"``, ``grip_force=10``);
        - a translation of +-2 cm along the approach axis, then a rotation of +-pi/16 about the gripper's x axis
          through the hand's base (``rotation_pivot=0``), about 1 Hz, 3 s each: the scene adds
          ``pi/T sin(pi t/T) dx`` per 1/60 s frame, 30 frames per swing, 5 swings and two halves per phase.

        The rest (the fingers' ratchet, no gravity) is the same in every configuration; ACRONYM's success test
        (the object touches both fingers) stays. Against FleX's labels (one run, 50 grasps per file, one session's
        run; measured before the contact normals and the friction creep, which it takes from the defaults): fit half
        0.822 against the defaults' 0.787, check half 0.734 against 0.721, at about a thirteenth of the defaults'
        speed (5.9 against 79 grasps/s there): a preset, not the default. FleX's 2.5 s wait after the shake is
        ``hold_time=2.5``, left out here as in those figures. ``overrides`` replace fields (e.g. ``trials=1``)."""
        fields = dict(close_speed=0.02, squeeze="motor", grip_force=10.0, shake_amplitude=0.02, shake_frequency=1.0,
                      shake_time=3.0, rotation_amplitude=float(np.pi / 16), rotation_pivot=0.0)
        return cls(**{**fields, **overrides})

    def contact(self, mass: float) -> tuple[float, float, float, float]:
        """The grip and contact constants for an object of ``mass`` (kg): the force a finger stops at (N),
        the normal stiffness (N/m) and damping (N s/m) of a patch of ``contact_area``, and the time step (s)."""
        if self.grip_force is None:
            grip = mass * self.grip_acceleration
        else:
            grip = min(self.grip_force, mass * self.max_grip_acceleration)
        k = grip / self.contact_depth
        omega = np.sqrt(k / mass)
        dt = min(self.dt, self.max_contact_phase / omega)
        if self.hand_mass is not None:  # a dynamic hand: the contact between two masses, and its drive
            reduced = mass * self.hand_mass / (mass + self.hand_mass)
            dt = min(dt, self.max_contact_phase / np.sqrt(k / reduced), self.max_contact_phase / (2 * np.pi * self.hand_drive_frequency))
        return grip, k, 2.0 * self.contact_damping * mass * omega, dt

    def close_time(self, max_aperture: float) -> float:
        """Duration of the closing phase for a gripper of ``max_aperture`` (s)."""
        return self.close_margin * (max_aperture / 2) / self.close_speed
