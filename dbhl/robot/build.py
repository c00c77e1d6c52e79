"""Build the robot as an MjSpec, in code, from its figures.

One body per link with the figures' inertials (explicit, so no geom adds mass), a hinge per joint,
a PD position actuator per joint (kp/kv from the figures, force limited to the effort limit),
primitive collision geoms (a box per sole, capsules/boxes on legs, torso, arms), primitive visuals
from the mesh bounding boxes, and the named sites and sensors the task reads.
"""

from __future__ import annotations

import mujoco
import numpy as np

from dbhl.robot import collision as col
from dbhl.robot.config import RobotModelConfig
from dbhl.robot.figures import LinkFigures, RobotFigures, load_figures

ROOT = "pelvis"
TORSO = "torso_link"
FEET = {"left": "left_ankle_roll_link", "right": "right_ankle_roll_link"}
FOOT_GEOMS = {"left": "left_foot", "right": "right_foot"}
SOLE_SITES = {"left": "left_sole", "right": "right_sole"}

# Sensor names and what they read; the task and the evaluator address sensors by these names.
SENSORS = (
    "imu_quat",  # framequat of the torso IMU site (world frame), as the real robot's IMU
    "imu_gyro",  # angular velocity in the IMU frame
    "imu_acc",  # specific force in the IMU frame (includes -g)
    "pelvis_pos",  # pelvis origin, world
    "pelvis_quat",  # pelvis orientation, world
    "pelvis_gyro",  # pelvis angular velocity in the pelvis frame
    "pelvis_linvel",  # pelvis origin linear velocity in the pelvis frame
    "root_com",  # centre of mass of the whole robot (subtree of the root), world
    "root_linvel",  # centre-of-mass linear velocity, world
    "root_angmom",  # angular momentum about the centre of mass, world
    "left_foot_contact",  # (n, force xyz, torque xyz, point xyz): foot on ground, world frame
    "right_foot_contact",
    "left_sole_pos",  # sole-centre sites, world
    "right_sole_pos",
    "left_sole_linvel",  # sole-centre linear velocity, world (feet slippage)
    "right_sole_linvel",
    # body-terrain contacts other than the soles (collision penalty): number of contacts found
    "pelvis_touch",
    "left_thigh_touch",
    "right_thigh_touch",
    "left_shank_touch",
    "right_shank_touch",
    "upper_body_touch",  # torso, arms and wrists (the torso's subtree)
)
# touch sensor -> (body, whole subtree?)
TOUCH_SENSORS = {
    "pelvis_touch": ("pelvis", False),
    "left_thigh_touch": ("left_hip_roll_link", False),
    "right_thigh_touch": ("right_hip_roll_link", False),
    "left_shank_touch": ("left_knee_link", False),
    "right_shank_touch": ("right_knee_link", False),
    "upper_body_touch": ("torso_link", True),
}

# distance sensors between the legs (RobotModelConfig.leg_gap_sensors), named
# "leg_gap/<left geom>/<right geom>"; a pair farther apart than the cutoff reads the cutoff
LEG_GAP_PREFIX = "leg_gap/"
LEG_GAP_CUTOFF = 0.1  # m

_RGBA = {
    "base": (0.25, 0.25, 0.3, 1.0),
    "torso": (0.7, 0.7, 0.75, 1.0),
    "leg": (0.35, 0.4, 0.5, 1.0),
    "arm": (0.55, 0.6, 0.7, 1.0),
    "wrist": (0.3, 0.3, 0.35, 1.0),
    "foot": (0.15, 0.15, 0.15, 1.0),
}


def _mirror(v: list[float] | tuple[float, ...], right: bool) -> list[float]:
    """The figures give left-side primitives; the right side mirrors y."""
    out = [float(x) for x in v]
    if right:
        out[1::3] = [-x for x in out[1::3]]
    return out


def _colour(link: LinkFigures) -> tuple[float, ...]:
    if link.name in FEET.values():
        return _RGBA["foot"]
    for key in ("wrist", "leg", "arm", "torso", "base"):
        if key in link.group:
            return _RGBA[key]
    return _RGBA["base"]


def _collision_primitives(link: LinkFigures, figs: RobotFigures) -> list[dict]:
    """Primitive collision shapes of one link, in its frame, from the figures."""
    c = figs.collision
    right = link.name.startswith("right_")
    short = link.name.removeprefix("left_").removeprefix("right_")
    if link.name in FEET.values():
        box = c["sole_box"]
        return [{"type": "box", "pos": box["pos"], "size": box["half_size"], "foot": True}]
    if link.name == ROOT:
        return [{"type": "box", "pos": c["pelvis"]["pos"], "size": c["pelvis"]["half_size"]}]
    if link.name == TORSO:
        return [{"type": "box", "pos": b["pos"], "size": b["half_size"]} for b in c["torso_link"]]
    if short in ("hip_roll_link", "knee_link", "shoulder_roll_link", "shoulder_yaw_link",
                 "elbow_link"):
        cap = c[short]
        return [{"type": "capsule", "fromto": _mirror(cap["fromto"], right),
                 "size": [cap["radius"], 0, 0]}]
    return []


def _leg_bits(body: str) -> tuple[int, int]:
    """(contype, conaffinity) bits that make a leg's geoms collide with the other leg's."""
    for side, own, other in (("left_", col.LEFT_LEG, col.RIGHT_LEG),
                             ("right_", col.RIGHT_LEG, col.LEFT_LEG)):
        if body.startswith(side) and any(k in body for k in ("hip", "knee", "ankle")):
            return own, other
    return 0, 0


def _add_geom(body: mujoco.MjsBody, prim: dict, *, name: str = "", visual: bool,
              rgba: tuple[float, ...], cfg: RobotModelConfig) -> None:
    g = body.add_geom()
    if name:
        g.name = name
    g.type = {"box": mujoco.mjtGeom.mjGEOM_BOX, "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE}[
        prim["type"]]
    g.size = np.asarray(prim["size"], dtype=float)
    if "fromto" in prim:
        g.fromto = np.asarray(prim["fromto"], dtype=float)
    else:
        g.pos = np.asarray(prim["pos"], dtype=float)
    g.rgba = np.asarray(rgba)
    if visual:
        g.contype, g.conaffinity, g.group = 0, 0, col.VISUAL_GROUP
    else:
        own, other = _leg_bits(body.name) if cfg.leg_collision else (0, 0)
        g.contype = col.ROBOT | own
        g.conaffinity = col.TERRAIN | (col.ROBOT if cfg.self_collision else 0) | other
        g.group = col.COLLISION_GROUP
        g.friction = np.array([cfg.foot_friction, 0.005, 0.0001])
        g.priority = 1  # the robot's friction decides its contacts (friction randomization)
        g.rgba = np.array([0.9, 0.3, 0.2, 0.5])
    g.mass = 0.0  # inertials are explicit; geoms carry no mass


def _add_visuals(body: mujoco.MjsBody, link: LinkFigures, prims: list[dict],
                 cfg: RobotModelConfig) -> None:
    rgba = _colour(link)
    if prims and link.name not in FEET.values():
        for p in prims:
            _add_geom(body, p, visual=True, rgba=rgba, cfg=cfg)
        return
    lo, hi = np.asarray(link.mesh_aabb[0]), np.asarray(link.mesh_aabb[1])
    box = {"type": "box", "pos": (lo + hi) / 2, "size": np.maximum((hi - lo) / 2, 1e-3)}
    _add_geom(body, box, visual=True, rgba=rgba, cfg=cfg)


def _add_link(parent: mujoco.MjsBody, link: LinkFigures, figs: RobotFigures,
              cfg: RobotModelConfig) -> mujoco.MjsBody:
    body = parent.add_body()
    body.name = link.name
    body.explicitinertial = True
    body.mass = link.mass
    body.ipos = np.asarray(link.com)
    body.fullinertia = np.asarray(link.inertia)
    if link.joint is None:
        body.add_freejoint().name = "floating_base_joint"
    else:
        j = link.joint
        body.pos = np.asarray(j.origin_xyz)
        body.quat = np.asarray(j.origin_quat)
        hinge = body.add_joint()
        hinge.name = j.name
        hinge.type = mujoco.mjtJoint.mjJNT_HINGE
        hinge.axis = np.asarray(j.axis)
        hinge.range = np.asarray(j.range)
        hinge.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        hinge.actfrcrange = np.array([-j.effort_limit, j.effort_limit])
        hinge.actfrclimited = mujoco.mjtLimited.mjLIMITED_TRUE
        hinge.armature = cfg.armature
        hinge.damping = np.array([cfg.damping, 0.0, 0.0])  # linear term only
        hinge.frictionloss = cfg.frictionloss
    prims = _collision_primitives(link, figs)
    side = "left" if link.name.startswith("left_") else "right"
    for i, p in enumerate(prims):
        if not (cfg.body_collision or p.get("foot")):
            continue
        name = FOOT_GEOMS[side] if p.get("foot") else f"{link.name}_collision{i}"
        _add_geom(body, p, name=name, visual=False, rgba=(1, 0, 0, 1), cfg=cfg)
    _add_visuals(body, link, prims, cfg)
    return body


def _add_sites(spec: mujoco.MjSpec, figs: RobotFigures) -> None:
    spec.body(ROOT).add_site(name="pelvis", size=[0.01, 0, 0])
    spec.body(TORSO).add_site(name="imu", pos=list(figs.imu_in_torso), size=[0.01, 0, 0])
    sole = figs.collision["sole"]
    for side, foot in FEET.items():
        pos = [sole["centre_xy"][0], sole["centre_xy"][1], sole["plane_z"]]
        spec.body(foot).add_site(name=SOLE_SITES[side], pos=pos, size=[0.01, 0, 0])


def _add_sensor(spec: mujoco.MjSpec, name: str, stype: mujoco.mjtSensor, objtype: mujoco.mjtObj,
                objname: str, **extra) -> None:
    s = spec.add_sensor(name=name, type=stype, objtype=objtype, objname=objname)
    for k, v in extra.items():
        setattr(s, k, v)


def _add_sensors(spec: mujoco.MjSpec, cfg: RobotModelConfig) -> None:
    S = mujoco.mjtSensor
    site, body = mujoco.mjtObj.mjOBJ_SITE, mujoco.mjtObj.mjOBJ_BODY
    _add_sensor(spec, "imu_quat", S.mjSENS_FRAMEQUAT, site, "imu")
    _add_sensor(spec, "imu_gyro", S.mjSENS_GYRO, site, "imu")
    _add_sensor(spec, "imu_acc", S.mjSENS_ACCELEROMETER, site, "imu")
    _add_sensor(spec, "pelvis_pos", S.mjSENS_FRAMEPOS, site, "pelvis")
    _add_sensor(spec, "pelvis_quat", S.mjSENS_FRAMEQUAT, site, "pelvis")
    _add_sensor(spec, "pelvis_gyro", S.mjSENS_GYRO, site, "pelvis")
    _add_sensor(spec, "pelvis_linvel", S.mjSENS_VELOCIMETER, site, "pelvis")
    _add_sensor(spec, "root_com", S.mjSENS_SUBTREECOM, body, ROOT)
    _add_sensor(spec, "root_linvel", S.mjSENS_SUBTREELINVEL, body, ROOT)
    _add_sensor(spec, "root_angmom", S.mjSENS_SUBTREEANGMOM, body, ROOT)
    fields = mujoco.mjtConDataField
    data_bits = sum(1 << int(f) for f in (fields.mjCONDATA_FOUND, fields.mjCONDATA_FORCE,
                                          fields.mjCONDATA_TORQUE, fields.mjCONDATA_POS))
    netforce = 3  # mjtConDataReduce: net wrench of all matching contacts, in the world frame
    # with the legs colliding, a contact sensor matches only contacts with the world body's geoms
    # (the terrain), so a foot on the other foot is not "foot on ground" nor a body-terrain touch
    ground = {"reftype": body, "refname": "world"} if cfg.leg_collision else {}
    for side, foot in FEET.items():
        _add_sensor(spec, f"{side}_foot_contact", S.mjSENS_CONTACT, body, foot,
                    intprm=[data_bits, netforce, 1], **ground)
        _add_sensor(spec, f"{side}_sole_pos", S.mjSENS_FRAMEPOS, site, SOLE_SITES[side])
        _add_sensor(spec, f"{side}_sole_linvel", S.mjSENS_FRAMELINVEL, site, SOLE_SITES[side])
    found_only = 1 << int(fields.mjCONDATA_FOUND)
    for name, (target, subtree) in TOUCH_SENSORS.items():
        _add_sensor(spec, name, S.mjSENS_CONTACT, mujoco.mjtObj.mjOBJ_XBODY if subtree else body,
                    target, intprm=[found_only, 0, 1], **ground)


def _add_leg_gap_sensors(spec: mujoco.MjSpec) -> None:
    """A distance sensor per (left-leg, right-leg) pair of collision geoms; the legs are the
    bodies that leg collision pairs (thigh, shank, foot)."""
    legs: dict[int, list[str]] = {col.LEFT_LEG: [], col.RIGHT_LEG: []}
    for body in spec.bodies:
        own, _ = _leg_bits(body.name)
        if own:
            legs[own] += [g.name for g in body.geoms if g.group == col.COLLISION_GROUP]
    geom = mujoco.mjtObj.mjOBJ_GEOM
    for left in legs[col.LEFT_LEG]:
        for right in legs[col.RIGHT_LEG]:
            _add_sensor(spec, f"{LEG_GAP_PREFIX}{left}/{right}", mujoco.mjtSensor.mjSENS_GEOMDIST,
                        geom, left, reftype=geom, refname=right, cutoff=LEG_GAP_CUTOFF)


def _add_actuators(spec: mujoco.MjSpec, figs: RobotFigures, cfg: RobotModelConfig) -> None:
    for name in figs.motor_order:
        j = figs.joint(name)
        act = spec.add_actuator(name=name.removesuffix("_joint"), target=name,
                                trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_position(kp=j.kp, kv=j.kd)
        act.forcerange = np.array([-j.effort_limit, j.effort_limit])
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.nsample = cfg.delay_samples  # zero-order hold of the delayed ctrl (interp 0)
        act.delay = 0.0


def build_robot_spec(robot: str = "h1_2", cfg: RobotModelConfig | None = None) -> mujoco.MjSpec:
    """The robot alone (no ground), floating base at the world origin, as an MjSpec."""
    cfg = cfg or RobotModelConfig()
    figs = load_figures(robot)
    spec = mujoco.MjSpec()
    spec.modelname = robot
    spec.compiler.degree = False
    spec.option.timestep = cfg.timestep
    spec.option.integrator = {
        "euler": mujoco.mjtIntegrator.mjINT_EULER,
        "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
        "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
        "rk4": mujoco.mjtIntegrator.mjINT_RK4,
    }[cfg.integrator]
    bodies = {None: spec.worldbody}
    for link in figs.links:  # parents precede children in the figures
        bodies[link.name] = _add_link(bodies[link.parent], link, figs, cfg)
    _add_sites(spec, figs)
    _add_sensors(spec, cfg)
    if cfg.leg_gap_sensors:
        _add_leg_gap_sensors(spec)
    _add_actuators(spec, figs, cfg)
    return spec


def default_joint_angles(robot: str = "h1_2") -> np.ndarray:
    """Default (standing) angle of every actuated joint, in motor order."""
    figs = load_figures(robot)
    return np.array([figs.joint(n).default_angle for n in figs.motor_order])
