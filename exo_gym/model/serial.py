"""Seed 000's serial exoskeleton in ``mujoco.MjSpec``: three exo links, springs k1..k4, exotendons TFD, TFP, TE.

The build half of the ``serial`` device (:mod:`exo_gym.devices.serial`): :class:`SerialBuild` is what
:func:`exo_gym.model.build.build_model` composes with a hand. Topology and parameters:
:class:`~exo_gym.model.params.ExoParams` (drawn in the README).
"""

from __future__ import annotations

import math

import mujoco

from exo_gym.model.hands.parametric import ALONG, DEPTH, SEGMENTS, Y_AXIS, add_site
from exo_gym.model.params import EXO_JOINTS, EXOTENDONS, JOINTS, ExoParams, ModelParams

SPRINGS = ("k1", "k2", "k3", "k4")


def _add_spring(spec, name: str, a: str, b: str, k: float, damping: float) -> mujoco.MjsTendon:
    t = spec.add_tendon(name=name)
    t.wrap_site(a)
    t.wrap_site(b)
    t.stiffness = [k, 0.0, 0.0]
    t.damping = [damping, 0.0, 0.0]
    t.width = 0.0006
    t.rgba = [0.2, 0.8, 0.2, 1]
    return t


def _exo(spec: mujoco.MjSpec, bodies, p: ModelParams, exo: ExoParams) -> list[mujoco.MjsBody]:
    fp = p.finger
    L, R = fp.lengths, fp.radii
    gofs = exo.guide_offset_m  # cable guide offset [m]
    hand = bodies[0]
    links = []
    for i, (seg, jname) in enumerate(zip(SEGMENTS, EXO_JOINTS)):
        ph = bodies[i + 1]
        # The exo link pivots coaxially with the finger joint it sits behind (frame = the phalanx frame at
        # exo angle 0). A dorsal bar at the stand-off height runs from the pivot plate to link_length_frac x l (0.9).
        b = ph.add_body(name=f"exo_{seg}", pos=[0.0, 0.0, 0.0])
        j = b.add_joint(name=jname, type=mujoco.mjtJoint.mjJNT_HINGE, axis=list(Y_AXIS))
        j.range = [-math.radians(30), math.radians(30)]  # mechanical stops of the pivot [OWN]
        j.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        j.damping = [exo.pivot_damping, 0.0, 0.0]
        j.armature = fp.armature
        top = R[i] + exo.standoff_m
        lk = exo.link_length_frac * L[i]
        bar = b.add_geom(name=f"exo_{seg}_link", type=mujoco.mjtGeom.mjGEOM_CAPSULE)
        bar.fromto = [0.0, 0, top, lk, 0, top]
        bar.size = [0.002, 0, 0]
        plate = b.add_geom(name=f"exo_{seg}_plate", type=mujoco.mjtGeom.mjGEOM_CAPSULE)
        plate.fromto = [0.0, -R[i] - 0.002, 0.0, 0.0, -R[i] - 0.002, top]
        plate.size = [0.0015, 0, 0]
        for g, frac in ((bar, 0.8), (plate, 0.2)):
            g.contype = g.conaffinity = 0
            g.mass = frac * exo.link_mass_per_m * (lk + top)
            g.rgba = [0.3, 0.3, 0.35, 1]
        add_site(b, f"exo{i + 1}_tip", [lk, 0, top])
        add_site(b, f"exo{i + 1}_top_d", [lk, 0, top + gofs])
        add_site(b, f"exo{i + 1}_palm_d", [lk, 0, -(R[i] + gofs)])  # palmar guide ring, gofs below
        # strap spring from the link tip around the finger to the palmar side of the phalanx: 2r + stand-off
        # long, so the +/-30 deg the pivot allows never collapses it (a short dorsal spring would snap through)
        add_site(ph, f"{seg}_strap", [lk, 0, -R[i]])
        if i == 0:
            add_site(b, "exo1_tail", [0.0, 0, top])
        links.append(b)
    rh = R[0] * 1.1
    add_site(hand, "base_k1", [-0.02 * fp.scale, 0, rh + exo.standoff_m])
    add_site(hand, "TE_origin", [-0.04 * fp.scale, 0, 0.9 * (R[0] + exo.standoff_m + gofs)])
    add_site(hand, "TFP_origin", [-0.04 * fp.scale, 0.001, -DEPTH * (R[0] + gofs)])
    add_site(hand, "TFD_origin", [-0.04 * fp.scale, -0.001, -DEPTH * (R[0] + gofs)])
    k = exo.stiffness
    _add_spring(spec, "k1", "base_k1", "exo1_tail", k[0], exo.spring_damping)
    for i, seg in enumerate(SEGMENTS):
        _add_spring(spec, SPRINGS[i + 1], f"exo{i + 1}_tip", f"{seg}_strap", k[i + 1], exo.spring_damping)

    # Exotendons run over a pulley at each finger joint (a wrap cylinder centred on the joint axis, i.e. on
    # the exo pivot, carried by the distal exo link): flexion cables under the finger through palmar guide
    # rings (radius r + g, g = guide_offset_m = 3 mm), the extension cable over the dorsal bars (radius r + stand-off + g). Their
    # moment arms stay constant and never flip sign at deep flexion.
    def exo_local(i: int, x: float, z: float) -> list[float]:
        """Phalanx-i frame point -> exo link i body frame (identical frames at exo angle 0)."""
        del i
        return [x, 0.0, z]

    def cross_joint(t: mujoco.MjsTendon, name: str, j: int, dorsal: bool = False) -> None:
        if dorsal:  # over the exo links: radius = height of the dorsal cable above the joint axis
            rc, sg, along, depth, tag = R[j] + exo.standoff_m + gofs, 1.0, 1.0, 0.9, "top"
        else:
            rc, sg, along, depth, tag = R[j] + gofs, -1.0, ALONG, DEPTH, "palm"
        if j == 0:
            t.wrap_site(add_site(hand, f"{name}_mcp_in", [-along * rc, 0, sg * depth * rc]))
        else:
            t.wrap_site(
                add_site(links[j - 1], f"{name}_{JOINTS[j]}_in", exo_local(j - 1, L[j - 1] - along * rc, sg * depth * rc))
            )
        cyl = f"pulley_{tag}_{JOINTS[j]}"
        if spec.geom(cyl) is None:
            g = links[j].add_geom(name=cyl, type=mujoco.mjtGeom.mjGEOM_CYLINDER)
            c = exo_local(j, 0.0, 0.0)
            g.fromto = [c[0], -R[j] * 0.5, c[2], c[0], R[j] * 0.5, c[2]]
            g.size = [rc, 0, 0]
            g.contype = g.conaffinity = 0
            g.density = 0.0
            g.group = 3
            if dorsal:  # side site on the child (as for the finger extensors)
                side_body, side_pos = links[j], exo_local(j, 0.0, 2 * rc)
            else:
                side_body = hand if j == 0 else links[j - 1]
                side_pos = [0, 0, -2 * rc] if j == 0 else exo_local(j - 1, L[j - 1], -2 * rc)
            add_site(side_body, f"{cyl}_side", side_pos)
        t.wrap_geom(cyl, f"{cyl}_side")
        t.wrap_site(add_site(links[j], f"{name}_{JOINTS[j]}_out", exo_local(j, along * rc, sg * depth * rc)))

    te = spec.add_tendon(name="TE")
    te.wrap_site("TE_origin")
    for j in range(3):
        cross_joint(te, "TE", j, dorsal=True)
    te.wrap_site("exo3_top_d")
    tfp = spec.add_tendon(name="TFP")
    tfp.wrap_site("TFP_origin")
    cross_joint(tfp, "TFP", 0)
    tfp.wrap_site("exo1_palm_d")
    tfd = spec.add_tendon(name="TFD")
    tfd.wrap_site("TFD_origin")
    for j in range(3):
        cross_joint(tfd, "TFD", j)
    tfd.wrap_site("exo3_palm_d")
    for t in (te, tfp, tfd):
        t.width = 0.0007
        t.rgba = [0.95, 0.5, 0.0, 1]
    return links


class SerialBuild:
    """The device-build protocol of :func:`exo_gym.model.build.build_model` for the serial exoskeleton."""

    actuator_names = EXOTENDONS

    def __init__(self, exo: ExoParams | None = None):
        self.exo = exo or ExoParams()

    def add_bodies(self, spec: mujoco.MjSpec, bodies, hand) -> None:
        _exo(spec, bodies, hand.params, self.exo)

    def finalize(self, spec: mujoco.MjSpec, m1: mujoco.MjModel, hand) -> None:
        """The pivots' mechanical stops get the finger's limit stiffness and impedance and their own damping
        (``ExoParams.stop_damping``); the springs their rest lengths at
        the hand's rest posture (exo links parallel to the phalanges)."""
        for jn in EXO_JOINTS:
            solref, solimp = hand.limit_solref(m1, jn)
            iw = float(m1.dof_invweight0[m1.jnt_dofadr[m1.joint(jn).id]])  # direct solref: acceleration units
            spec.joint(jn).solref_limit, spec.joint(jn).solimp_limit = [solref[0], -self.exo.stop_damping * iw], solimp
        d1 = mujoco.MjData(m1)
        d1.qpos[:] = hand.rest_qpos(m1)
        mujoco.mj_fwdPosition(m1, d1)
        for name in SPRINGS:
            L0 = float(d1.ten_length[m1.tendon(name).id])
            spec.tendon(name).springlength = [L0, L0]

    def add_actuators(self, spec: mujoco.MjSpec, m1: mujoco.MjModel, hand) -> None:
        """TFD, TFP, TE: tension = limit x activation, first-order lag (servo + cable)."""
        del m1, hand
        for name in EXOTENDONS:
            a = spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_TENDON)
            a.dyntype = mujoco.mjtDyn.mjDYN_FILTEREXACT
            a.dynprm = [self.exo.tension_timeconst_s] + [0.0] * 9
            a.gaintype = mujoco.mjtGain.mjGAIN_FIXED
            a.gainprm = [-self.exo.max_tension_n] + [0.0] * 9  # negative: pulls (tension = -force)
            a.biastype = mujoco.mjtBias.mjBIAS_NONE
            a.ctrlrange = [0.0, 1.0]
            a.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
            a.actlimited = mujoco.mjtLimited.mjLIMITED_TRUE
            a.actrange = [0.0, 1.0]
