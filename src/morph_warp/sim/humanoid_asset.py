"""The SMPL humanoid as MJCF: generation from the skeleton and shape tables, and reading it back.

The humanoid has one body per SMPL joint (24, named by the SMPL joint names, nested as the SMPL
tree). Body frames sit at the joints and are aligned with the world in the rest pose (no body
rotation); a body's ``pos`` is its skeleton offset from the parent, the root's ``pos`` places the
rest pose standing on the floor z = 0 (its lowest body point, the soles, at z = 0).

Joints: a free joint on the pelvis (``pelvis_root``) and three hinges on every other body, named
``<body>_x``, ``<body>_y``, ``<body>_z`` after their axes (the body frame's x, y, z; in the rest
pose x points to the character's left, y backwards, z up: the character faces -Y). Hinges of one
body compose in file order, each about its axis in the frame already rotated by the ones before
it (MuJoCo's and Newton's convention), so a body with hinge order (x, y, z) has the local rotation
R = Rx(a) Ry(b) Rz(c). That Euler chain is singular where its middle angle is +-90 degrees, which for
the shoulders (arm along +-x at rest) would be the arms hanging down, the most common arm pose; the
shoulders therefore use the order (z, x, y), singular only at a 90-degree upper-arm twist away from
the T-pose. :data:`HINGE_ORDER` lists every body's order.

Geoms come from :func:`morph_warp.motion.body_shapes.smpl_body_shapes` (geom ``i`` on body ``i``),
one density for all of them chosen for the requested total mass, ``contype="1" conaffinity="0"``
so that geoms never collide with each other (MuJoCo needs ``contype & conaffinity`` of one geom
against the other's) but do collide with a default ground plane (``contype = conaffinity = 1``).

Angles in the file are radians (``<compiler angle="radian"/>``); MJCF quaternions are (w, x, y, z),
everything returned here is (x, y, z, w).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from morph_warp.motion.body_shapes import BOX, CAPSULE, SPHERE, BodyShapes, smpl_body_shapes
from morph_warp.motion.joint_limits import HINGE_ORDER, joint_group, joint_ranges  # noqa: F401  (part of this module's API)
from morph_warp.motion.skeleton import Skeleton, smpl_skeleton
from morph_warp.motion.surface import lowest_height

AXIS_NAMES = "xyz"
_AXIS_VECTORS = ("1 0 0", "0 1 0", "0 0 1")
_GEOM_TYPES = {SPHERE: "sphere", CAPSULE: "capsule", BOX: "box"}

DEFAULT_TOTAL_MASS_KG = 70.0
DEFAULT_ARMATURE = 0.02
# MuJoCo's default geom friction: sliding, torsional (m), rolling (m)
DEFAULT_FRICTION = (1.0, 0.005, 0.0001)

@dataclass(frozen=True)
class HumanoidSpec:
    """Everything the humanoid file says, as arrays (what the Newton layer builds from).

    Attributes:
        names: the 24 body names (SMPL joint order).
        parents: (24,) int64 parent body index, -1 for the root; parents precede children.
        body_pos: (24, 3) float64 metres; row 0 the root's world position (standing on z = 0),
            other rows the offset from the parent body's frame (all frames world-aligned at rest).
        hinge_axes: (24, 3) int64 axis index (0 = x, 1 = y, 2 = z) of each body's hinges in
            composition order; row 0 (the free root) is -1.
        hinge_limits: (24, 3, 2) float64 lower/upper limit of each hinge in radians, in the order of
            ``hinge_axes``; row 0 is 0.
        armature: (24, 3) float64 hinge armature, kg m^2 (row 0 is 0).
        shapes: the collision shapes (body frames).
        density: (S,) float64 geom densities, kg/m^3.
        friction: (S, 3) float64 sliding, torsional (m), rolling (m) friction.
    """

    names: tuple
    parents: np.ndarray
    body_pos: np.ndarray
    hinge_axes: np.ndarray
    hinge_limits: np.ndarray
    armature: np.ndarray
    shapes: BodyShapes
    density: np.ndarray
    friction: np.ndarray

    @property
    def body_count(self) -> int:
        return len(self.names)

    @property
    def total_mass_kg(self) -> float:
        """Sum of geom volume times density, kg (overlapping geoms count twice, as in MuJoCo)."""
        return float(np.sum(shape_volumes(self.shapes) * self.density))

    def skeleton(self) -> Skeleton:
        """The skeleton the file encodes (row 0 of the offsets is the standing root position)."""
        return Skeleton(tuple(self.names), self.parents.copy(), self.body_pos.copy())


def shape_volumes(shapes: BodyShapes) -> np.ndarray:
    """(S,) float64 volume of every shape, m^3 (sphere, capsule = cylinder + two half spheres, box)."""
    r = shapes.size[:, 0]
    sphere = 4.0 / 3.0 * np.pi * r**3
    capsule = np.pi * r**2 * 2.0 * shapes.size[:, 1] + sphere
    box = 8.0 * np.prod(shapes.size, axis=-1)
    return np.select([shapes.kind == SPHERE, shapes.kind == CAPSULE, shapes.kind == BOX], [sphere, capsule, box])


def standing_root_position(shapes: BodyShapes, skeleton: Skeleton) -> np.ndarray:
    """(3,) root position that puts the rest pose's lowest body point on the floor z = 0, metres."""
    rest = skeleton.rest_positions()
    bodies = np.concatenate([rest, np.tile([0.0, 0.0, 0.0, 1.0], (skeleton.joint_count, 1))], axis=-1)
    h = float(lowest_height(shapes, bodies[None])[0])
    return rest[0] - np.array([0.0, 0.0, h])


def humanoid_spec(
    shapes: BodyShapes | None = None,
    skeleton: Skeleton | None = None,
    *,
    total_mass_kg: float = DEFAULT_TOTAL_MASS_KG,
    armature: float = DEFAULT_ARMATURE,
    friction: tuple = DEFAULT_FRICTION,
) -> HumanoidSpec:
    """The humanoid description from the skeleton and shape tables.

    Args:
        shapes: collision shapes (default: ``smpl_body_shapes(skeleton)``).
        skeleton: the 24-joint SMPL skeleton, Z-up metres (default: SMPL neutral).
        total_mass_kg: total mass; one density for all geoms is chosen to give it.
        armature: hinge armature, kg m^2.
        friction: geom friction (sliding, torsional m, rolling m).
    """
    sk = skeleton if skeleton is not None else smpl_skeleton()
    shapes = shapes if shapes is not None else smpl_body_shapes(sk)
    if sk.joint_count != 24 or tuple(sk.names) != tuple(smpl_skeleton().names):
        raise ValueError("the humanoid needs the 24 SMPL joints in SMPL order")
    if not total_mass_kg > 0:
        raise ValueError(f"total_mass_kg must be > 0, got {total_mass_kg}")
    n = sk.joint_count
    body_pos = np.array(sk.offsets, dtype=np.float64)
    body_pos[0] = standing_root_position(shapes, sk)
    axes = np.full((n, 3), -1, dtype=np.int64)
    limits = np.zeros((n, 3, 2))
    arm = np.zeros((n, 3))
    for j in range(1, n):
        order = HINGE_ORDER[sk.names[j]]
        axes[j] = order
        limits[j] = joint_ranges(sk.names[j])[list(order)]
        arm[j] = armature
    density = np.full(shapes.count, total_mass_kg / float(np.sum(shape_volumes(shapes))))
    return HumanoidSpec(
        names=tuple(sk.names),
        parents=np.asarray(sk.parents, dtype=np.int64).copy(),
        body_pos=body_pos,
        hinge_axes=axes,
        hinge_limits=limits,
        armature=arm,
        shapes=shapes,
        density=density,
        friction=np.tile(np.asarray(friction, dtype=np.float64), (shapes.count, 1)),
    )


def _fmt(values) -> str:
    """Space-separated numbers, rounded to 1e-9 and written without trailing zeros (deterministic)."""
    out = []
    for v in np.atleast_1d(np.asarray(values, dtype=np.float64)):
        v = round(float(v), 9) + 0.0  # + 0.0 turns -0.0 into 0.0
        out.append(np.format_float_positional(v, trim="-"))
    return " ".join(out)


def spec_to_mjcf(spec: HumanoidSpec) -> str:
    """Serialise a :class:`HumanoidSpec` as an MJCF XML string (deterministic)."""
    root = ET.Element("mujoco", model="smpl_humanoid")
    ET.SubElement(root, "compiler", angle="radian", autolimits="true", inertiafromgeom="true")
    world = ET.SubElement(root, "worldbody")
    elements = {-1: world}
    shapes = spec.shapes
    for j in range(spec.body_count):
        name = spec.names[j]
        body = ET.SubElement(elements[int(spec.parents[j])], "body", name=name, pos=_fmt(spec.body_pos[j]))
        elements[j] = body
        if spec.parents[j] < 0:
            ET.SubElement(body, "freejoint", name=f"{name}_root")
        else:
            for k in range(3):
                a = int(spec.hinge_axes[j, k])
                ET.SubElement(
                    body,
                    "joint",
                    name=f"{name}_{AXIS_NAMES[a]}",
                    type="hinge",
                    axis=_AXIS_VECTORS[a],
                    range=_fmt(spec.hinge_limits[j, k]),
                    limited="true",
                    armature=_fmt(spec.armature[j, k]),
                )
        for s in np.nonzero(shapes.body == j)[0]:
            x, y, z, w = shapes.quat[s]
            size = shapes.size[s]
            n_size = {SPHERE: 1, CAPSULE: 2, BOX: 3}[int(shapes.kind[s])]
            ET.SubElement(
                body,
                "geom",
                name=shapes.names[s],
                type=_GEOM_TYPES[int(shapes.kind[s])],
                size=_fmt(size[:n_size]),
                pos=_fmt(shapes.pos[s]),
                quat=_fmt([w, x, y, z]),
                density=_fmt(spec.density[s]),
                friction=_fmt(spec.friction[s]),
                contype="1",
                conaffinity="0",
            )
    ET.indent(root, space="  ")
    header = (
        "<!-- SMPL humanoid for morph-warp, generated by scripts/make_humanoid.py from the SMPL neutral\n"
        f"     skeleton and smpl_body_shapes(); total mass {spec.total_mass_kg:.3f} kg. Do not edit by hand. -->\n"
    )
    return header + ET.tostring(root, encoding="unicode") + "\n"


def humanoid_mjcf(
    shapes: BodyShapes | None = None,
    skeleton: Skeleton | None = None,
    *,
    total_mass_kg: float = DEFAULT_TOTAL_MASS_KG,
    armature: float = DEFAULT_ARMATURE,
    friction: tuple = DEFAULT_FRICTION,
) -> str:
    """MJCF XML of the SMPL humanoid (see the module docstring); arguments as :func:`humanoid_spec`."""
    return spec_to_mjcf(
        humanoid_spec(shapes, skeleton, total_mass_kg=total_mass_kg, armature=armature, friction=friction)
    )


def _floats(element: ET.Element, attr: str, count: int) -> np.ndarray:
    text = element.get(attr)
    if text is None:
        raise ValueError(f"<{element.tag} name={element.get('name')!r}> has no '{attr}'")
    values = np.array([float(v) for v in text.split()])
    if values.shape != (count,):
        raise ValueError(f"<{element.tag} name={element.get('name')!r}> '{attr}' needs {count} numbers, got {text!r}")
    return values


def parse_humanoid_mjcf(xml: str) -> HumanoidSpec:
    """Read a humanoid file written by :func:`spec_to_mjcf` back into a :class:`HumanoidSpec`.

    Only this module's dialect is understood (explicit attributes on every element, radians, no
    defaults classes); anything else raises ValueError.
    """
    root = ET.fromstring(xml)
    compiler = root.find("compiler")
    if compiler is None or compiler.get("angle") != "radian":
        raise ValueError('expected <compiler angle="radian"/>')
    world = root.find("worldbody")
    tops = [] if world is None else world.findall("body")
    if len(tops) != 1:
        raise ValueError("expected exactly one root <body> in <worldbody>")

    names, parents, body_pos, axes, limits, arm = [], [], [], [], [], []
    g_body, g_kind, g_pos, g_quat, g_size, g_names, g_density, g_friction = [], [], [], [], [], [], [], []
    kinds = {v: k for k, v in _GEOM_TYPES.items()}

    def visit(body: ET.Element, parent: int) -> None:
        j = len(names)
        names.append(body.get("name"))
        parents.append(parent)
        body_pos.append(_floats(body, "pos", 3))
        if body.get("quat") is not None or body.get("euler") is not None:
            raise ValueError(f"body {names[-1]!r} is rotated; the humanoid's body frames are world-aligned")
        joints = body.findall("joint")
        if parent < 0:
            if body.find("freejoint") is None or joints:
                raise ValueError("the root body needs a <freejoint> and no hinges")
            axes.append((-1, -1, -1))
            limits.append(np.zeros((3, 2)))
            arm.append(np.zeros(3))
        else:
            if len(joints) != 3 or any(jt.get("type") != "hinge" for jt in joints):
                raise ValueError(f"body {names[-1]!r} needs exactly three hinge joints")
            ax = []
            for jt in joints:
                vec = tuple(_floats(jt, "axis", 3))
                unit = [tuple(float(c) for c in v.split()) for v in _AXIS_VECTORS]
                if vec not in unit:
                    raise ValueError(f"joint {jt.get('name')!r} axis {vec} is not a body axis")
                ax.append(unit.index(vec))
            if sorted(ax) != [0, 1, 2]:
                raise ValueError(f"body {names[-1]!r} hinges must cover x, y and z once each")
            axes.append(tuple(ax))
            limits.append(np.stack([_floats(jt, "range", 2) for jt in joints]))
            arm.append(np.array([float(jt.get("armature", "0")) for jt in joints]))
        for geom in body.findall("geom"):
            kind = kinds.get(geom.get("type"))
            if kind is None:
                raise ValueError(f"geom {geom.get('name')!r} has unsupported type {geom.get('type')!r}")
            n_size = {SPHERE: 1, CAPSULE: 2, BOX: 3}[kind]
            size = np.zeros(3)
            size[:n_size] = _floats(geom, "size", n_size)
            w, x, y, z = _floats(geom, "quat", 4)
            g_body.append(j)
            g_kind.append(kind)
            g_pos.append(_floats(geom, "pos", 3))
            g_quat.append(np.array([x, y, z, w]) / np.linalg.norm([x, y, z, w]))
            g_size.append(size)
            g_names.append(geom.get("name"))
            g_density.append(float(geom.get("density")))
            g_friction.append(_floats(geom, "friction", 3))
        for child in body.findall("body"):
            visit(child, j)

    visit(tops[0], -1)
    # the file nests bodies depth first; restore SMPL order (parents precede children there too)
    smpl_names = smpl_skeleton().names
    if sorted(names) != sorted(smpl_names):
        raise ValueError(f"the bodies must be the 24 SMPL joints, got {names}")
    order = [names.index(n) for n in smpl_names]
    new_index = {old: new for new, old in enumerate(order)}
    shape_order = sorted(range(len(g_body)), key=lambda s: (new_index[g_body[s]], s))
    shapes = BodyShapes(
        body=np.array([new_index[g_body[s]] for s in shape_order], dtype=np.int32),
        kind=np.array([g_kind[s] for s in shape_order], dtype=np.int32),
        pos=np.array([g_pos[s] for s in shape_order]),
        quat=np.array([g_quat[s] for s in shape_order]),
        size=np.array([g_size[s] for s in shape_order]),
        # the foot shapes are the first geoms of the ankle and foot bodies
        foot=np.array(
            [
                [new_index[g_body[s]] for s in shape_order].index(smpl_skeleton().index(n))
                for n in ("left_ankle", "left_foot", "right_ankle", "right_foot")
            ],
            dtype=np.int32,
        ),
        names=tuple(g_names[s] for s in shape_order),
    )
    return HumanoidSpec(
        names=tuple(names[o] for o in order),
        parents=np.array([new_index[parents[o]] if parents[o] >= 0 else -1 for o in order], dtype=np.int64),
        body_pos=np.array([body_pos[o] for o in order]),
        hinge_axes=np.array([axes[o] for o in order], dtype=np.int64),
        hinge_limits=np.array([limits[o] for o in order]),
        armature=np.array([arm[o] for o in order]),
        shapes=shapes,
        density=np.array([g_density[s] for s in shape_order]),
        friction=np.array([g_friction[s] for s in shape_order]),
    )
