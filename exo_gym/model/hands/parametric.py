"""The parametric hand: the finger of seed 001's subject tables with four extrinsic muscles, in ``mujoco.MjSpec``.

The default hand of :func:`exo_gym.model.build.build_model` (``hand="parametric"``).

Frame: the MCP joint centre is the origin, the finger points along +x, the dorsal side is +z, and every
hinge turns about +y, so a positive angle is flexion (the fingertip moves palmar, -z). Gravity is -z
(palm down, the exoskeleton on the back of the hand).

Muscle paths (FDP, FDS, EDC, EIP) are MuJoCo spatial tendons: an origin where the tendon leaves the
carpal tunnel / extensor retinaculum (wrist fixed, ``literature.md``), a pulley site on the metacarpal,
then at each crossed joint a wrap cylinder on the child phalanx. For flexors the cylinder centre sits
``e`` distal of the joint axis, so the moment arm is ~ r0 + e sin(q) and grows with flexion (Ketchum
1978); extensor cylinders are centred on the axis (constant arm). Moment arm = -d(length)/dq, flexion
positive, measured by finite differences of tendon length (``tests/test_model.py``).

Moment arms the TH1 index model yields [mm] (flexion positive; the other joints at 0 deg;
``python -m exo_gym.model.hands.parametric`` prints this table):

==========  ======================  ======================  ======================
muscle      MCP 0 / 45 / 90 deg     PIP 0 / 45 / 90 deg     DIP 0 / 45 / 80 deg
==========  ======================  ======================  ======================
FDP          8.8 / 10.1 / 11.2       8.5 /  9.8 / 10.9       5.7 /  6.5 /  7.1
FDS         10.5 / 12.1 / 13.4       7.2 /  8.3 /  9.2       0 (does not cross)
EDC         -7.0 / -7.0 / -7.0      -3.5 / -3.5 / -3.5      -2.0 / -2.0 / -2.0
EIP         -6.5 / -6.5 / -6.5      -3.2 / -3.2 / -3.2      -1.8 / -1.8 / -1.8
==========  ======================  ======================  ======================

(Ketchum 1978: FDP 10.1 / 9.8 / 6.5, FDS 12.1 / 8.3 mm at MCP / PIP / DIP.) The test suite checks these
values against the model, so the table cannot drift from the code.

Muscle lengths: MuJoCo muscles have inextensible tendons and normalise fibre length through the actuator
``lengthrange`` and ``range``. We set ``lengthrange`` to the path-length extremes over the range of motion
and ``range`` so that the normalised fibre length is ``1 + (L - L_rest) / L_opt`` (``L_opt`` from MoBL,
``L_rest`` the path length at the rest posture): the fibre excursion per radian is r / L_opt, as in
OpenSim with a stiff tendon.

Joint reaction forces: a force sensor at a site on each child phalanx at the joint centre (MuJoCo
convention: the interaction between the site's body and its parent). See ``exo_gym.sim`` for the
tendon correction that makes this the full reaction force.
"""

from __future__ import annotations

import functools
import math

import mujoco
import numpy as np

from exo_gym.errors import ParameterError, route_mujoco_warnings
from exo_gym.model.params import JOINTS, MUSCLES, ModelParams, MuscleParams
from exo_gym.model.passive import add_passive_moments
from exo_gym.model.paths import MIN_WRAP_RADIUS_M, PathOffsets

SEGMENTS = ("proximal", "middle", "distal")
#: The joints' hinge axis (+y; flexion to -z), shared with devices that add their own hinges.
Y_AXIS = (0.0, 1.0, 0.0)
#: Via sites this many r0 from the wrap cylinder along the bone, and this many r0 from the bone axis [OWN]
#: (shared with devices that route cables the same way, e.g. the serial exotendons).
ALONG = 1.1
DEPTH = 0.3


def add_site(body: mujoco.MjsBody, name: str, pos, size: float = 0.0008, rgba=(0.9, 0.9, 0.2, 1.0)) -> str:
    """A small site on ``body`` at ``pos`` (body frame) in the hidden group 4; returns its name."""
    s = body.add_site(name=name, pos=list(pos))
    s.size = [size, 0, 0]
    s.rgba = list(rgba)
    s.group = 4
    return name


def _wrap_cylinder(body: mujoco.MjsBody, name: str, x: float, radius: float, half_width: float, z: float = 0.0) -> str:
    g = body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_CYLINDER)
    g.fromto = [x, -half_width, z, x, half_width, z]
    g.size = [radius, 0, 0]
    g.contype = 0
    g.conaffinity = 0
    g.density = 0.0
    g.group = 3
    g.rgba = [0.5, 0.5, 0.9, 0.3]
    return name


def _finger(spec: mujoco.MjSpec, p: ModelParams) -> list[mujoco.MjsBody]:
    fp = p.finger
    lengths, radii, masses = fp.lengths, fp.radii, fp.masses()
    world = spec.worldbody
    # Metacarpal / hand: fixed (welded to world). Visual only.
    hand = world.add_body(name="hand")
    g = hand.add_geom(name="metacarpal", type=mujoco.mjtGeom.mjGEOM_CAPSULE)
    g.fromto = [-0.07 * fp.scale, 0, 0, -radii[0], 0, 0]
    g.size = [radii[0] * 1.1, 0, 0]
    g.contype = g.conaffinity = 0
    g.rgba = [0.85, 0.7, 0.6, 1]
    bodies = [hand]
    parent = hand
    for i, (seg, joint) in enumerate(zip(SEGMENTS, JOINTS)):
        pos = [0.0, 0.0, 0.0] if i == 0 else [lengths[i - 1], 0.0, 0.0]
        b = parent.add_body(name=seg, pos=pos)
        j = b.add_joint(name=joint, type=mujoco.mjtJoint.mjJNT_HINGE, axis=list(Y_AXIS))
        lo, hi = fp.rom_deg[i]
        j.range = [math.radians(lo), math.radians(hi)]
        j.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        j.solimp_limit = [fp.limit_solimp[0], fp.limit_solimp[1], fp.limit_solimp[2], 0.5, 2.0]
        j.damping = [fp.damping[i], 0.0, 0.0]
        j.armature = fp.armature
        g = b.add_geom(name=f"{seg}_bone", type=mujoco.mjtGeom.mjGEOM_CAPSULE)
        g.fromto = [0.0, 0, 0, lengths[i], 0, 0]
        g.size = [radii[i], 0, 0]
        g.contype = g.conaffinity = 0
        g.rgba = [0.9, 0.75, 0.65, 1]
        set_cylinder_inertia(b, masses[i], lengths[i], radii[i])
        # joint-centre site for the reaction force sensor
        add_site(b, f"{joint}_jc", [0, 0, 0], size=0.0015, rgba=(1, 0, 0, 1))
        bodies.append(b)
        parent = b
    add_passive_moments(spec, fp)  # the non-linear passive joint moments (exo_gym.model.passive)
    if fp.dip_pip_coupling > 0:
        orl = spec.add_tendon(name="orl")  # fixed tendon: q_DIP - ratio * q_PIP
        orl.wrap_joint("dip", 1.0)
        orl.wrap_joint("pip", -fp.dip_pip_ratio)
        orl.stiffness = [fp.dip_pip_coupling, 0.0, 0.0]
        r0 = math.radians(fp.rest_deg[2]) - fp.dip_pip_ratio * math.radians(fp.rest_deg[1])
        orl.springlength = [r0, r0]
    return bodies


def _muscle_path(spec: mujoco.MjSpec, bodies, p: ModelParams, m: MuscleParams) -> mujoco.MjsTendon:
    """Spatial tendon: origin, metacarpal pulley, then per crossed joint a wrap cylinder on the child.

    Via sites flank each cylinder at ``ALONG`` r0 from it and ``DEPTH`` r0 below (above) the bone axis,
    i.e. inside the cylinder's tangent band, so the path wraps the cylinder over the whole range of motion
    (a tendon held in its sheath, no bowstringing). The cylinder centre sits ``e`` distal of the joint on
    the child, so the arm is about r0 - e at 0 deg, r0 at 45 deg and r0 + e at 90 deg (measured: see the
    module docstring). ``p.paths`` moves sites and cylinders from this default (``exo_gym.model.paths``);
    the side sites that pick the wrap side stay put, and must stay outside their cylinder.
    """
    fp = p.finger
    s = fp.scale
    sign = -1.0 if m.flexor else 1.0  # palmar (-z) for flexors, dorsal (+z) for extensors
    arms = [(r0 * 1e-3 * s, e * 1e-3 * s) for r0, e in m.moment_arm_mm]
    paths = p.paths or PathOffsets()

    def off(element: str, n: int) -> tuple[float, ...]:
        return tuple(v * 1e-3 * s for v in paths.get(m.name, element, n))

    def site(body, element: str, x: float, z: float) -> str:
        dx, dz = off(element, 2)
        return add_site(body, f"{m.name}_{element}", [x + dx, 0, z + dz])

    t = spec.add_tendon(name=m.name)
    t.width = 0.0008
    t.rgba = [0.8, 0.1, 0.1, 1] if m.flexor else [0.1, 0.3, 0.8, 1]
    hand = bodies[0]
    r_mcp = arms[0][0]
    # extensors wrap the outside of the bend: sites nearly level with the cylinder top keep the straight
    # line through the cylinder and the wrap arc below 180 deg up to full flexion
    along, depth = (ALONG, DEPTH) if m.flexor else (1.0, 0.9)
    t.wrap_site(site(hand, "origin", -0.07 * s, sign * depth * r_mcp))
    for i in range(m.insertion):  # FDS (insertion 2) crosses MCP and PIP only
        r0, e = arms[i]
        parent, child = bodies[i], bodies[i + 1]
        x_joint = 0.0 if i == 0 else fp.lengths[i - 1]
        t.wrap_site(site(parent, f"{JOINTS[i]}_in", x_joint - along * r0, sign * depth * r0))
        dx, dz, dr = off(f"wrap_{JOINTS[i]}", 3)
        radius = r0 + dr
        if radius < MIN_WRAP_RADIUS_M:
            raise ParameterError(
                f"muscle_paths[{m.name}][wrap_{JOINTS[i]}].dr={dr / s * 1e3:g} mm leaves a radius of "
                f"{radius * 1e3:.2f} mm; valid radius is >= {MIN_WRAP_RADIUS_M * 1e3:g} mm"
            )
        cyl = _wrap_cylinder(child, f"{m.name}_wrap_{JOINTS[i]}", e + dx, radius, fp.radii[i] * 0.5, z=dz)
        # side site: flexors on the parent, extensors on the child (each keeps the wrap on the right side
        # up to full flexion); in the child frame at 0 deg both sit at (side_x, 2 r0) from the joint
        side_body, side_x = (parent, x_joint) if m.flexor else (child, e)
        side = add_site(side_body, f"{m.name}_side_{JOINTS[i]}", [side_x, 0, sign * 2.0 * r0])
        gap = math.hypot((0.0 if m.flexor else e) - (e + dx), sign * 2.0 * r0 - dz) - radius
        if gap <= 0:
            raise ParameterError(
                f"muscle_paths[{m.name}][wrap_{JOINTS[i]}] puts the cylinder over its side site: the "
                f"site is {gap / s * 1e3:.2f} mm outside it, valid is > 0 mm; move it less"
            )
        t.wrap_geom(cyl, side)
        name = "insertion" if i == m.insertion - 1 else f"{JOINTS[i]}_out"
        t.wrap_site(site(child, name, e + along * r0, sign * depth * r0))
    return t


#: Margin of the wrap-validity checks [mm at the reference finger] [OWN]: sites stay this far outside their
#: cylinder and the straight path this far inside it (the default design keeps >= 0.2 mm everywhere).
WRAP_MARGIN_MM = 0.05
#: Angles per joint at which wrap validity is checked [OWN].
CLEARANCE_GRID = 12
CLEARANCE_KINDS = ("straight path passes inside the cylinder", "in-site outside", "out-site outside", "side site outside")


def wrap_clearances(model: mujoco.MjModel, p: ModelParams, muscle: str) -> np.ndarray:
    """Wrap-validity margins [mm at the reference finger] of a muscle's path in a compiled model.

    Per wrap cylinder of joint j, at ``CLEARANCE_GRID`` angles of j over its range of motion (sagittal
    plane, parent frame), four margins (``CLEARANCE_KINDS``): the straight segment from the ``<j>_in``
    site (parent) to the next site (child) passes inside the cylinder (so the tendon wraps it, as the
    default design does over the whole range), and the two sites and the side site stay outside it. A
    path that breaks them slips off its cylinder somewhere in the range: a jump in the moment arm.
    Shape (n_cylinders * CLEARANCE_GRID * 4,), ordered cylinder, angle, kind.
    """
    mp = {m.name: m for m in p.muscles}[muscle]
    fp = p.finger
    out = []
    for ji in range(mp.insertion):
        j = JOINTS[ji]
        xj = 0.0 if ji == 0 else fp.lengths[ji - 1]
        nxt = "insertion" if ji == mp.insertion - 1 else f"{j}_out"
        p_in = model.site_pos[model.site(f"{muscle}_{j}_in").id][[0, 2]] - (xj, 0.0)
        p_out = model.site_pos[model.site(f"{muscle}_{nxt}").id][[0, 2]]
        side = model.site_pos[model.site(f"{muscle}_side_{j}").id][[0, 2]]
        gid = model.geom(f"{muscle}_wrap_{j}").id
        c, r = model.geom_pos[gid][[0, 2]], model.geom_size[gid, 0]
        th = np.radians(np.linspace(*fp.rom_deg[ji], CLEARANCE_GRID))
        cs, sn = np.cos(th)[:, None], np.sin(th)[:, None]

        def to_parent(v):  # child (x, z) -> parent frame at every angle (hinge about +y, flexion to -z)
            return np.hstack([cs * v[0] + sn * v[1], -sn * v[0] + cs * v[1]])

        cc, po = to_parent(c), to_parent(p_out)
        d = po - p_in
        t = np.clip(np.sum((cc - p_in) * d, 1) / np.sum(d * d, 1), 0.0, 1.0)[:, None]
        seg = np.linalg.norm(p_in + t * d - cc, axis=1)
        sp = np.broadcast_to(side - (xj, 0.0), cc.shape) if mp.flexor else to_parent(side)  # flexors': on the parent
        out.append(
            np.column_stack(
                [
                    r - seg,
                    np.linalg.norm(p_in - cc, axis=1) - r,
                    np.linalg.norm(po - cc, axis=1) - r,
                    np.linalg.norm(sp - cc, axis=1) - r,
                ]
            )
        )
    return np.concatenate(out).ravel() / (1e-3 * fp.scale)


@functools.lru_cache(maxsize=16)
def default_clearances(finger, muscles) -> dict[str, np.ndarray]:
    """``wrap_clearances`` of every muscle of the default (unmoved) paths of this finger."""
    p = ModelParams(finger=finger, muscles=muscles)
    m = ParametricHand(p).make_spec()[0].compile()
    return {mus.name: wrap_clearances(m, p, mus.name) for mus in muscles}


def clearance_lower_bounds(p: ModelParams, muscle: str) -> np.ndarray:
    """Lower bounds of ``wrap_clearances`` for a moved path of ``muscle``.

    Sites (kinds 1-3) must stay outside their cylinder by min(WRAP_MARGIN_MM, the default path's value);
    the straight path (kind 0) must stay inside it by the margin wherever the default design's does. Where
    the default's does not (extensors at MCP hyperextension, on the concave side), the tendon leaves the
    cylinder by design and there is no bound.
    """
    ref = default_clearances(p.finger, p.muscles)[muscle].reshape(-1, 4)
    lb = np.minimum(WRAP_MARGIN_MM, ref)
    lb[:, 0] = np.where(ref[:, 0] >= WRAP_MARGIN_MM, WRAP_MARGIN_MM, -np.inf)
    return lb.ravel()


#: Largest change of a moment arm per degree accepted from a moved path [mm/deg] [OWN]: the default paths
#: change by <= 0.04 mm/deg; a path that slips off a cylinder jumps by 0.4-6 mm within one degree.
MAX_ARM_STEP_MM_PER_DEG = 0.25


def check_paths(model: mujoco.MjModel, p: ModelParams) -> None:
    """Reject moved paths that slip off a cylinder or turn a flexor into an extensor (or back).

    For every muscle ``p.paths`` moves: the wrap clearances against ``clearance_lower_bounds``; then, on a
    1-degree grid over each crossed joint's range (the others at 0), the moment arm keeps its sign
    (flexors flex, extensors extend) and changes by at most ``MAX_ARM_STEP_MM_PER_DEG`` per degree.
    """
    if p.paths is None or not p.paths.entries:
        return
    d = mujoco.MjData(model)
    for mus in sorted({mus for mus, _, _ in p.paths.entries}):
        mp = {m.name: m for m in p.muscles}[mus]
        c = wrap_clearances(model, p, mus).reshape(mp.insertion, CLEARANCE_GRID, 4)
        lb = clearance_lower_bounds(p, mus).reshape(c.shape)
        bad = np.argwhere(c < lb - 1e-6)
        if len(bad):
            ji, ai, k = bad[0]
            ang = np.linspace(*p.finger.rom_deg[ji], CLEARANCE_GRID)[ai]
            raise ParameterError(
                f"muscle_paths[{mus}] breaks the wrap at the {JOINTS[ji].upper()} at {ang:.0f} deg: "
                f"{CLEARANCE_KINDS[k]} by {c[ji, ai, k]:.3f} mm, valid is >= {lb[ji, ai, k]:.3f} mm; move the "
                f"sites/cylinder less"
            )
        role = "flexor" if mp.flexor else "extensor"
        for ji in range(mp.insertion):
            lo, hi = p.finger.rom_deg[ji]
            angles = np.arange(lo, hi + 0.5, 1.0)
            arms = sweep_moment_arms(model, (mus,), JOINTS[ji], angles, d)[:, 0]
            wrong = np.flatnonzero(arms <= 0) if mp.flexor else np.flatnonzero(arms >= 0)
            if len(wrong):
                i = wrong[0]
                raise ParameterError(
                    f"muscle_paths[{mus}] gives the {role} a moment arm of {arms[i]:+.2f} mm at the "
                    f"{JOINTS[ji].upper()} at {angles[i]:.0f} deg; valid is "
                    f"{'> 0 (flexion)' if mp.flexor else '< 0 (extension)'}"
                )
            step = np.abs(np.diff(arms))
            if step.max() > MAX_ARM_STEP_MM_PER_DEG:
                i = int(np.argmax(step))
                raise ParameterError(
                    f"muscle_paths[{mus}] makes the {JOINTS[ji].upper()} moment arm jump by "
                    f"{step[i]:.2f} mm between {angles[i]:.0f} and {angles[i + 1]:.0f} deg (valid: <= "
                    f"{MAX_ARM_STEP_MM_PER_DEG:g} mm/deg): the tendon slips off its cylinder"
                )


def sweep_moment_arms(model: mujoco.MjModel, tendons, joint: str, angles_deg, data: mujoco.MjData | None = None) -> np.ndarray:
    """Moment arms [mm] (flexion positive, -d(length)/dq from MuJoCo's tendon Jacobian) of ``tendons`` about
    ``joint`` at each of ``angles_deg``, every other joint at 0; shape (len(angles_deg), len(tendons))."""
    d = data if data is not None else mujoco.MjData(model)
    J = np.zeros((model.ntendon, model.nv))
    adr, dof = model.joint(joint).qposadr[0], model.joint(joint).dofadr[0]
    tids = [model.tendon(t).id for t in tendons]
    out = np.empty((len(angles_deg), len(tids)))
    for i, ang in enumerate(angles_deg):
        d.qpos[:] = 0.0
        d.qpos[adr] = math.radians(ang)
        mujoco.mj_fwdPosition(model, d)
        mujoco.mju_sparse2dense(J, d.ten_J, model.ten_J_rownnz, model.ten_J_rowadr, model.ten_J_colind)
        out[i] = -J[tids, dof] * 1e3
    return out


def rest_qpos(model: mujoco.MjModel, p: ModelParams) -> np.ndarray:
    """qpos of the rest posture (finger at ``rest_deg``; every other joint, e.g. a device's, at 0)."""
    q = np.zeros(model.nq)
    for j, deg in zip(JOINTS, p.finger.rest_deg):
        q[model.joint(j).qposadr[0]] = math.radians(deg)
    return q


def _tendon_length_extremes(model: mujoco.MjModel, p: ModelParams, names) -> dict[str, tuple[float, float, float]]:
    """Path length (min, max, at rest) of each named tendon over a grid of the finger's range of motion."""
    data = mujoco.MjData(model)
    adr = [model.joint(j).qposadr[0] for j in JOINTS]
    grids = [np.linspace(math.radians(lo), math.radians(hi), 9) for lo, hi in p.finger.rom_deg]
    ids = [model.tendon(n).id for n in names]
    lens = []
    for a in grids[0]:
        for b in grids[1]:
            for c in grids[2]:
                data.qpos[:] = 0
                data.qpos[adr] = (a, b, c)
                mujoco.mj_fwdPosition(model, data)
                lens.append(data.ten_length[ids].copy())
    lens = np.array(lens)
    data.qpos[:] = rest_qpos(model, p)
    mujoco.mj_fwdPosition(model, data)
    rest = data.ten_length[ids].copy()
    return {n: (lens[:, i].min(), lens[:, i].max(), rest[i]) for i, n in enumerate(names)}


def set_options(spec: mujoco.MjSpec, p) -> None:
    """The simulation options every hand shares (``p``: its params with ``timestep`` and ``gravity``)."""
    spec.compiler.degree = False
    spec.compiler.autolimits = True
    spec.option.timestep = p.timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.gravity = [0, 0, -9.81 if p.gravity else 0.0]
    # no contacts in this model: skip collision detection entirely
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT


def set_cylinder_inertia(body: mujoco.MjsBody, mass: float, length: float, radius: float) -> None:
    """Mass and inertia of a solid cylinder of the tabulated length and radius along the body's +x (capsule
    caps would double count the joint regions)."""
    body.explicitinertial = True
    body.mass = mass
    body.ipos = [length / 2, 0, 0]
    iyy = mass * (3 * radius * radius + length * length) / 12.0
    body.inertia = [0.5 * mass * radius * radius, iyy, iyy]


def add_sensors_and_view(spec: mujoco.MjSpec, scale: float) -> None:
    """What every hand ends with: the ``jrf_<joint>`` force sensors at the ``<joint>_jc`` sites, the ``side``
    camera and the key light."""
    for j in JOINTS:
        spec.add_sensor(name=f"jrf_{j}", type=mujoco.mjtSensor.mjSENS_FORCE, objtype=mujoco.mjtObj.mjOBJ_SITE, objname=f"{j}_jc")
    cam = spec.worldbody.add_camera(name="side", pos=[0.04 * scale, -0.28 * scale, -0.01])
    cam.quat = [math.cos(math.pi / 4), math.sin(math.pi / 4), 0, 0]
    light = spec.worldbody.add_light(name="key", pos=[0.05, -0.3, 0.3])
    light.dir = [0, 1, -1]


def limit_solref(finger, m1: mujoco.MjModel, joint: str) -> tuple[list[float], list[float]]:
    """(solref, solimp) of a joint limit: the finger's (``FingerParams``) limit stiffness/damping in torque units.
    MuJoCo's direct solref is an acceleration gain, so it is scaled by the joint's inverse inertia
    (dof_invweight0)."""
    iw = float(m1.dof_invweight0[m1.jnt_dofadr[m1.joint(joint).id]])
    fp = finger
    return [-fp.limit_stiffness * iw, -fp.limit_damping * iw], [
        fp.limit_solimp[0],
        fp.limit_solimp[1],
        fp.limit_solimp[2],
        0.5,
        2.0,
    ]


class ParametricHand:
    """The hand protocol of :func:`exo_gym.model.build.build_model`, for the parametric finger.

    * ``make_spec()`` -> (spec, bodies): options, the finger's bodies and joints (hand, proximal, middle,
      distal), its muscle paths, the joint reaction force sensors, the camera and the light;
    * ``finalize(spec, m1)`` after the first compile: the path checks, the joint-limit impedance in torque
      units and the muscle actuators (their length ranges need the compiled paths);
    * ``rest_qpos(model)``; ``joints``, ``muscles`` (names, in order); ``params`` (:class:`ModelParams`);
    * ``limit_solref(m1, joint)``: the finger's joint-limit solref for any hinge (a device uses it for its own
      mechanical stops so they behave like the finger's).
    """

    name = "parametric"
    joints = JOINTS
    muscles = MUSCLES
    muscle_sets = ("extrinsic",)  # the values of the env's ``muscles`` keyword this hand takes

    @classmethod
    def from_options(cls, subject: str, finger: str, timestep: float, paths=None, muscles: str | None = None) -> ParametricHand:
        """The hand from the environment's keywords."""
        from exo_gym.model.params import FingerParams

        if muscles not in (None, "extrinsic"):
            raise ParameterError(
                f"muscles={muscles!r} is not available on hand='parametric' (it has the four extrinsic "
                "muscles); valid: 'extrinsic' (or hand='mobl' for 'all')"
            )
        if paths is not None and paths.hand != "parametric":
            raise ParameterError(
                f"muscle_paths is a hand={paths.hand!r} file; hand='parametric' needs one written for it "
                "(`exo-gym optimize-moment-arms --hand parametric`)"
            )
        return cls(ModelParams(finger=FingerParams(subject=subject, finger=finger), timestep=timestep, paths=paths))

    def __init__(self, params: ModelParams | None = None):
        self.params = params or ModelParams()
        if not isinstance(self.params, ModelParams):
            raise ParameterError(f"hand params={self.params!r} must be an exo_gym.model.params.ModelParams")

    def make_spec(self) -> tuple[mujoco.MjSpec, list]:
        p = self.params
        spec = mujoco.MjSpec()
        spec.modelname = f"exo_gym_{p.finger.subject}_{p.finger.finger}"
        set_options(spec, p)
        bodies = _finger(spec, p)
        for m in p.muscles:
            _muscle_path(spec, bodies, p, m)
        add_sensors_and_view(spec, p.finger.scale)
        return spec, bodies

    def limit_solref(self, m1: mujoco.MjModel, joint: str) -> tuple[list[float], list[float]]:
        """See :func:`limit_solref` (a device uses it for its own mechanical stops)."""
        return limit_solref(self.params.finger, m1, joint)

    def finalize(self, spec: mujoco.MjSpec, m1: mujoco.MjModel) -> None:
        p = self.params
        check_paths(m1, p)
        ext = _tendon_length_extremes(m1, p, MUSCLES)
        for jn in JOINTS:
            spec.joint(jn).solref_limit, spec.joint(jn).solimp_limit = self.limit_solref(m1, jn)
        md = p.muscle_dynamics
        for mp in p.muscles:
            lmin, lmax, lrest = ext[mp.name]
            a = spec.add_actuator(name=mp.name, target=mp.name, trntype=mujoco.mjtTrn.mjTRN_TENDON)
            lo = md.lnorm_at_rest + (lmin - lrest) / mp.optimal_fiber_length_m
            hi = md.lnorm_at_rest + (lmax - lrest) / mp.optimal_fiber_length_m
            a.set_to_muscle(
                timeconst=list(md.timeconst_s),
                tausmooth=0.0,
                range=[lo, hi],
                force=mp.max_force_n,
                lmin=0.5,
                lmax=1.6,
                vmax=md.vmax,
                fpmax=md.fpmax,
                fvmax=1.4,
            )
            a.lengthrange = [lmin, lmax]
            a.ctrlrange = [0.0, 1.0]
            a.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE

    def rest_qpos(self, model: mujoco.MjModel) -> np.ndarray:
        return rest_qpos(model, self.params)


HANDS = {"parametric": ParametricHand}


def moment_arm_table(p: ModelParams | None = None, angles_deg=((0, 45, 90), (0, 45, 90), (0, 45, 80))) -> dict:
    """Moment arms [mm] (flexion positive) of each muscle at the given angles of each joint, the other
    joints at 0 deg, from central finite differences of tendon length.

    Tendon lengths are the paths' geometry alone, so the hand's own spec (the builder's first pass: bodies and
    paths, checked as :meth:`ParametricHand.finalize` checks them) gives the numbers ``build_model`` would; the
    builder composes hands, so a hand does not import it."""
    route_mujoco_warnings()
    p = p or ModelParams()
    spec, _ = ParametricHand(p).make_spec()
    m = spec.compile()
    check_paths(m, p)
    d = mujoco.MjData(m)
    out: dict[str, dict[str, list[float]]] = {}
    h = 1e-5
    for mus in MUSCLES:
        tid = m.tendon(mus).id
        out[mus] = {}
        for ji, j in enumerate(JOINTS):
            adr = m.joint(j).qposadr[0]
            vals = []
            for ang in angles_deg[ji]:
                L = []
                for sgn in (1, -1):
                    d.qpos[:] = 0
                    d.qpos[adr] = math.radians(ang) + sgn * h
                    mujoco.mj_fwdPosition(m, d)
                    L.append(d.ten_length[tid])
                vals.append(-(L[0] - L[1]) / (2 * h) * 1e3)
            out[mus][j] = vals
    return out


if __name__ == "__main__":  # pragma: no cover - documentation helper
    tab = moment_arm_table()
    for mus, row in tab.items():
        print(mus, "  ".join(f"{j}: " + " / ".join(f"{v:5.1f}" for v in vals) for j, vals in row.items()))
