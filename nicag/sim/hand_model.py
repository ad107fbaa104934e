"""The hand in the MuJoCo scene, built from its URDF: servos, couplings, contact
exclusions and a wrist welded to a mocap target."""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np

from nicag.sim.config import SimConfig
from nicag.sim.contact_model import contact_properties, stiff_constraint

WRIST_TARGET = "nicag_wrist_target"
HAND_RGBA = (0.72, 0.72, 0.76, 1.0)


def servo_gains(spec, config: SimConfig) -> dict[str, np.ndarray]:
    """Servo numbers per joint in theta order: kp, effort, armature, kv.

    kp = effort / (servo_error * range): a servo held back by servo_error of its range
    pushes with its full effort. armature (reflected rotor inertia) is raised to
    kp / omega^2, omega = 2 pi servo_bandwidth, so no servo rings faster than that.
    kv tops the joint's own URDF damping up to critical damping, 2 kp / omega, so no
    servo overshoots.
    """
    effort = np.where(np.isfinite(spec.effort) & (spec.effort > 0), spec.effort, config.default_effort)
    span = spec.upper - spec.lower
    span = np.where(np.isfinite(span) & (span > 0), span, math.pi)
    kp = effort / (config.servo_error * span)
    omega = 2 * math.pi * config.servo_bandwidth
    armature = kp / omega**2
    kv = np.maximum(0.0, 2 * kp / omega - spec.damping)
    return {"kp": kp, "effort": effort, "armature": armature, "kv": kv}


def closing_direction(spec) -> np.ndarray:
    """+1, -1 or 0 per joint: the sign of (closed - pregrasp), the way a joint closes."""
    return np.sign(np.round(spec.closed - spec.pregrasp, 9))


def hand_spec(hand, config: SimConfig) -> mujoco.MjSpec:
    """An MjSpec of the hand from its URDF, ready for the object to be added."""
    info = hand.urdf_info
    spec = mujoco.MjSpec.from_file(str(hand.spec.urdf))
    spec.compiler.fusestatic = False  # keep fingertip frames (fixed-joint links) as bodies
    spec.compiler.discardvisual = False  # URDF visuals are dropped on parsing; keep the sky
    spec.compiler.boundmass = 1e-5  # links with tiny or missing inertials stay simulable
    spec.compiler.boundinertia = 1e-10
    spec.compiler.balanceinertia = True
    _resolve_meshes(spec, info)
    if info.geometry_source == "visual":
        _add_shapes(spec, info)  # MuJoCo reads only <collision> from a URDF
    _set_options(spec, config)
    _add_couplings(spec, hand.spec, config)
    _add_servos(spec, hand.spec, config)
    root = spec.body(info.root_link)
    for body in _bodies(root):
        body.gravcomp = 1.0  # an arm carries the hand: gravity acts on the object only
    for geom in spec.geoms:
        contact_properties(geom, config)
        geom.rgba = HAND_RGBA
    for a, b in excluded_link_pairs(info):
        spec.add_exclude(bodyname1=a, bodyname2=b)
    _add_wrist(spec, info.root_link, config)
    _add_lighting(spec)
    return spec


def excluded_link_pairs(info) -> list[tuple[str, str]]:
    """Link pairs that never collide: across a joint (fixed chains counting as one link),
    and the root link against the links it carries directly (the finger bases) and the
    links one joint below those (the proximal phalanges, on the palm's edge)."""
    parent = {j.child: (j.parent, j.type) for j in info.joints}

    def rigid(link):  # the link a fixed-joint chain hangs from
        while link in parent and parent[link][1] == "fixed":
            link = parent[link][0]
        return link

    groups: dict[str, list[str]] = {}
    for link in info.links:
        groups.setdefault(rigid(link), []).append(link)

    def between(a: str, b: str) -> set:
        return {tuple(sorted((x, y))) for x in groups[a] for y in groups[b] if x != y}

    pairs = set()
    for link in groups:
        pairs |= between(link, link)
        if link in parent:
            pairs |= between(link, rigid(parent[link][0]))
    root = rigid(info.root_link)
    carried = [link for link in groups if link in parent and rigid(parent[link][0]) == root]
    for base in carried:
        for link in groups:
            if link in parent and rigid(parent[link][0]) == base:
                pairs |= between(root, link)
    return sorted(pairs)


def _set_options(spec: mujoco.MjSpec, config: SimConfig) -> None:
    opt = spec.option
    opt.timestep = config.timestep
    opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC if config.elliptic_cones else mujoco.mjtCone.mjCONE_PYRAMIDAL
    opt.impratio = config.impratio
    opt.iterations = int(config.solver_iterations)
    opt.ls_iterations = int(config.line_search_iterations)
    opt.noslip_iterations = int(config.noslip_iterations)
    opt.gravity = [0.0, 0.0, 0.0]
    # a bad state must stay visible (NaN) for the instability check, not be silently reset
    opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)


def _add_couplings(spec: mujoco.MjSpec, spec_hand, config: SimConfig) -> None:
    """Joint equalities from the HandSpec (the source of truth), replacing URDF mimics."""
    for eq in list(spec.equalities):
        if eq.type == mujoco.mjtEq.mjEQ_JOINT:
            spec.delete(eq)
    for c in spec_hand.couplings:
        eq = spec.add_equality(type=mujoco.mjtEq.mjEQ_JOINT, objtype=mujoco.mjtObj.mjOBJ_JOINT,
                               name1=c.follower, name2=c.source, name=f"nicag_coupling_{c.follower}")
        data = np.zeros(len(eq.data))
        data[:2] = (c.offset, c.multiplier)  # polynomial q1 = offset + multiplier * q2
        eq.data = data
        eq.solref, eq.solimp = stiff_constraint(config)


def _add_servos(spec: mujoco.MjSpec, spec_hand, config: SimConfig) -> None:
    """One position servo per free joint, in theta order; followers get none."""
    gains = servo_gains(spec_hand, config)
    followers = {c.follower for c in spec_hand.couplings}
    for k, name in enumerate(spec_hand.joint_names):
        joint = spec.joint(name)
        joint.armature = max(float(joint.armature), float(gains["armature"][k]))
        joint.actfrclimited = mujoco.mjtLimited.mjLIMITED_FALSE  # the servo's force range limits it
        joint.solref_limit, joint.solimp_limit = stiff_constraint(config)
        if name in followers:
            continue
        effort = float(gains["effort"][k])
        servo = spec.add_actuator(name=f"nicag_servo_{name}", target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        servo.set_to_position(kp=float(gains["kp"][k]), kv=float(gains["kv"][k]))
        servo.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        servo.forcerange = [-effort, effort]
        servo.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE  # the squeeze may aim past a limit


def _add_wrist(spec: mujoco.MjSpec, root_link: str, config: SimConfig) -> None:
    """A free root link welded to a mocap body: moving the target moves the hand."""
    spec.body(root_link).add_freejoint(name="nicag_wrist_free")
    spec.worldbody.add_body(name=WRIST_TARGET, mocap=True)
    weld = spec.add_equality(type=mujoco.mjtEq.mjEQ_WELD, objtype=mujoco.mjtObj.mjOBJ_BODY,
                             name1=WRIST_TARGET, name2=root_link, name="nicag_wrist_weld")
    data = np.zeros(len(weld.data))
    data[6] = data[10] = 1.0  # identity relative pose (quaternion at 6:10); torquescale 1
    weld.data = data
    weld.solref = [config.weld_timeconst, 1.0]


def _add_lighting(spec: mujoco.MjSpec) -> None:
    """A light background and soft lights for pictures; no effect on the dynamics."""
    sky = spec.add_texture(name="nicag_sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
                           builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT, width=64, height=64)
    sky.rgb1 = [1.0, 1.0, 1.0]
    sky.rgb2 = [0.82, 0.85, 0.9]
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.55, 0.55, 0.55]
    light = spec.worldbody.add_light(name="nicag_key_light")
    light.pos = [0.4, -0.4, 1.0]
    light.dir = [-0.4, 0.4, -1.0]
    light.diffuse = [0.4, 0.4, 0.4]


_GEOM_TYPES = {"box": mujoco.mjtGeom.mjGEOM_BOX, "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
               "sphere": mujoco.mjtGeom.mjGEOM_SPHERE, "mesh": mujoco.mjtGeom.mjGEOM_MESH}


def _add_shapes(spec: mujoco.MjSpec, info) -> None:
    """Geoms for the shapes nicag's URDF reader found (its visual ones, when the URDF has no
    collision geometry), so the simulated hand has the surface the rest of nicag uses."""
    for link, shapes in info.geometry.items():
        body = spec.body(link)
        for k, shape in enumerate(shapes):
            quat = np.zeros(4)
            mujoco.mju_mat2Quat(quat, np.ascontiguousarray(shape.origin[:3, :3]).reshape(-1))
            geom = body.add_geom(type=_GEOM_TYPES[shape.kind], pos=shape.origin[:3, 3], quat=quat)
            if shape.kind == "box":
                geom.size = [v / 2 for v in shape.size]
            elif shape.kind == "cylinder":
                geom.size = [shape.size[0], shape.size[1] / 2, 0.0]
            elif shape.kind == "sphere":
                geom.size = [shape.size[0], 0.0, 0.0]
            else:
                mesh = spec.add_mesh(name=f"nicag_{link}_{k}", file=str(shape.mesh_path), scale=list(shape.scale))
                geom.meshname = mesh.name


def _bodies(body):
    yield body
    for child in body.bodies:
        yield from _bodies(child)


def _resolve_meshes(spec: mujoco.MjSpec, info) -> None:
    """Point every URDF mesh at the file nicag's URDF reader found (package:// and the like)."""
    found = {}
    for shapes in info.geometry.values():
        for shape in shapes:
            if shape.mesh_path is not None:
                found.setdefault(Path(shape.mesh_path).name, str(shape.mesh_path))
    for mesh in spec.meshes:
        name = Path(mesh.file).name
        if name in found:
            mesh.file = found[name]
