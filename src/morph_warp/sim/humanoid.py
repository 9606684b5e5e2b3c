"""The SMPL humanoid in Newton: add it to a ModelBuilder, and build replicated worlds with SolverMuJoCo.

Body order. ``ModelBuilder.add_mjcf`` adds bodies in the file's depth-first nesting order
(pelvis, left_hip, left_knee, left_ankle, left_foot, right_hip, ...), which is not SMPL's joint
order (pelvis, left_hip, right_hip, spine1, left_knee, ...). So :func:`add_smpl_humanoid` reads
the bundled ``assets/smpl_humanoid.xml`` with :func:`~morph_warp.sim.humanoid_asset.parse_humanoid_mjcf`
and adds links, joints and shapes through the builder API in SMPL order: body ``j``, joint ``j`` and
shape ``j`` of the humanoid are SMPL joint ``j``, so ``state.body_q`` viewed as (N, 24, 7) is in
SMPL order in every world, and every body's label is its SMPL joint name. (Newton allows any
parent-before-child order; SolverMuJoCo sorts bodies into MuJoCo's tree order internally and maps
them back, warning that the order is not depth first; :func:`build_humanoid_worlds` silences that
warning.) tests/test_humanoid.py checks that SolverMuJoCo compiles this model and ``add_mjcf``'s
model of the same file into the same MuJoCo model, and that both simulate the same trajectories.

Joints: a FREE root on the pelvis, then one D6 joint with three angular axes per other body, in the
body's hinge order (:data:`~morph_warp.sim.humanoid_asset.HINGE_ORDER`), with the file's limits and
armature. Every hinge DoF gets a position drive (``JointTargetMode.POSITION``, ``target_ke/kd`` from
:mod:`morph_warp.sim.pd_gains`) that SolverMuJoCo turns into one MuJoCo actuator per DoF when it is
constructed; set different gains before building the solver, or call
``solver.notify_model_changed(newton.ModelFlags.JOINT_DOF_FORCE_PROPERTIES)`` after changing
``model.joint_target_ke/kd``. Targets go in ``control.joint_target_q`` in the ``joint_q`` layout of
:mod:`morph_warp.motion.joint_coords` (free root 7 coordinates — not driven — then 69 hinge angles).

Shapes never collide with each other (they share the negative collision group
:data:`HUMANOID_COLLISION_GROUP`), only with other things in the world such as the ground plane;
SolverMuJoCo compiles this into the file's ``contype="1" conaffinity="0"``-equivalent masks.
"""

from __future__ import annotations

import contextlib
import math
import threading
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import newton
import numpy as np
import warp as wp

from morph_warp.motion.body_shapes import BOX, CAPSULE, SPHERE
from morph_warp.motion import joint_coords
from morph_warp.sim.humanoid_asset import AXIS_NAMES, HumanoidSpec, parse_humanoid_mjcf
from morph_warp.sim.pd_gains import pd_gains

# Joint limits keep MuJoCo's implicit softness (solreflimit 0.02 1), as ``add_mjcf`` of the file gives
# them; Newton keeps this per-DoF provenance flag among its MuJoCo solver's private constants.
from newton._src.solvers.mujoco.constants import SOLREF_MODE_MJCF_DEFAULT  # noqa: E402

HUMANOID_ASSET = "smpl_humanoid.xml"

# Constraint capacity per world. Newton's estimate (njmax 64) overflowed on an H100 once the
# humanoids fell and touched the floor with many shapes (4 contact rows per pyramidal contact plus
# joint limits), which silently drops constraints; these hold a lying humanoid with all limits active.
DEFAULT_SOLVER_OPTIONS = {"njmax": 256, "nconmax": 64}
# Newton collision group of the humanoid's shapes (negative: collides with everything but itself)
HUMANOID_COLLISION_GROUP = -1


DENSE_FACTOR_BLOCK_DIM = 64
"""threads a world's dense tile Cholesky of the mass matrix launches with. MuJoCo Warp's own 32 made an env step 1.51x
slower than the sparse path on an H100 at 16,384 worlds; 64 made it 1.28x faster (128: 1.09x, 256: 1.21x;
``benchmarks/step_profile.py --block-dims``, benchmarks/RESULTS.md)"""
_MJW_LIMIT_LOCK = threading.Lock()  # a caller may build worlds in threads (refine itself builds them in its main thread)


@contextlib.contextmanager
def dense_mass_factorization(block_dofs: int):
    """While a solver is built, let MuJoCo Warp factorise mass-matrix blocks of up to ``block_dofs`` DoFs densely
    (a ``block_dofs`` under MuJoCo Warp's own limit, e.g. 0, keeps that limit).

    MuJoCo Warp factorises each kinematic tree's block of the mass matrix with one tile Cholesky per world up to
    ``M_BLOCK_DENSE_MAX`` (64) DoFs, and beyond that by sparse LDL: one kernel launch per tree level, with atomic
    updates. The humanoid is one tree of 75 DoFs, so it took the sparse path, 29 levels a factorisation, and on an
    H100 at 16,384 worlds that kernel was 43% of the GPU time of an env step (benchmarks/RESULTS.md,
    ``benchmarks/step_profile.py``). Both paths factorise the same matrix: 120 solver steps of 4 falling humanoids
    end within 2e-6 of each other (CPU). MuJoCo Warp reads the limit from its private ``types`` module when it lays
    out the model, so it is raised there for the build and put back after; where that attribute is missing (another
    MuJoCo Warp) the build keeps MuJoCo Warp's own choice. Builds under it take a lock, so that two at once (in a
    caller's threads) neither read nor restore each other's limit."""
    try:
        from mujoco_warp._src import types as mjw_types
    except ImportError:
        mjw_types = None
    with _MJW_LIMIT_LOCK:
        old = getattr(mjw_types, "M_BLOCK_DENSE_MAX", None)
        if old is None:
            yield
            return
        mjw_types.M_BLOCK_DENSE_MAX = max(int(old), int(block_dofs))
        try:
            yield
        finally:
            mjw_types.M_BLOCK_DENSE_MAX = old


def set_dense_factor_threads(solver, threads: int) -> None:
    """Launch ``solver``'s dense tile Cholesky of the mass matrix (factorisation, and factorisation with solve) with
    ``threads`` threads a world (MuJoCo Warp's ``BlockDim`` of the built model). MuJoCo Warp reads it at each launch,
    so it takes effect from the next step, and in a CUDA graph from its capture."""
    dims = solver.mjw_model.block_dim
    dims.cholesky_factorize = dims.cholesky_factorize_solve = int(threads)


@dataclass(frozen=True)
class HumanoidLayout:
    """Where one humanoid lives in a Newton model and what its joints are.

    Index ranges are those of the builder the humanoid was added to (for a template added to an
    empty builder and replicated, world ``w`` uses ``w * count + start`` with the counts below).

    Attributes:
        body_names: the 24 body labels, SMPL joint order.
        body_start, joint_start, shape_start: first body / joint / shape index of the humanoid.
        coord_start, dof_start: first ``joint_q`` / ``joint_qd`` index of the humanoid.
        body_count: 24. joint_coord_count: 76. joint_dof_count: 75. shape_count: shapes added.
        hinge_coord_start: 7, offset of the first hinge angle within the humanoid's ``joint_q``.
        hinge_dof_start: 6, offset of the first hinge rate within the humanoid's ``joint_qd``.
        hinge_axes: (24, 3) int64 hinge order of each body (row 0, the root, is -1).
        hinge_body: (69,) int64 body (SMPL joint) of each hinge, in ``joint_q`` order.
        hinge_axis: (69,) int64 axis of each hinge (0 = x, 1 = y, 2 = z in the body frame).
        hinge_names: the 69 hinge names ``<body>_<axis>``.
        hinge_lower, hinge_upper: (69,) float64 joint limits, radians.
        dof_kp, dof_kd: (75,) float64 drive gains per DoF (N m/rad, N m s/rad; 0 for the root).
        rest_joint_q: (76,) float64 the rest pose standing on z = 0 (root at the file's position).
        total_mass_kg: the humanoid's mass from the file's geoms, kg.
    """

    body_names: tuple
    body_start: int
    joint_start: int
    shape_start: int
    coord_start: int
    dof_start: int
    body_count: int
    joint_coord_count: int
    joint_dof_count: int
    shape_count: int
    hinge_coord_start: int
    hinge_dof_start: int
    hinge_axes: np.ndarray
    hinge_body: np.ndarray
    hinge_axis: np.ndarray
    hinge_names: tuple
    hinge_lower: np.ndarray
    hinge_upper: np.ndarray
    dof_kp: np.ndarray
    dof_kd: np.ndarray
    rest_joint_q: np.ndarray
    total_mass_kg: float


def load_humanoid_spec(path: str | Path | None = None) -> HumanoidSpec:
    """The humanoid description from an MJCF file (default: the bundled ``assets/smpl_humanoid.xml``)."""
    if path is None:
        from morph_warp.assets import asset_path

        path = asset_path(HUMANOID_ASSET)
    return parse_humanoid_mjcf(Path(path).read_text())


def _shape_cfg(builder: newton.ModelBuilder, density: float, friction: np.ndarray) -> newton.ModelBuilder.ShapeConfig:
    cfg = builder.default_shape_cfg.copy()
    cfg.density = float(density)
    cfg.mu = float(friction[0])
    cfg.mu_torsional = float(friction[1])
    cfg.mu_rolling = float(friction[2])
    # a negative group collides with everything except itself: no self-collision, ground contact
    cfg.collision_group = HUMANOID_COLLISION_GROUP
    return cfg


TOE_BODIES = ("left_foot", "right_foot")
"""the toe bodies (SMPL's foot joint is the toe base), whose drives ``toe_gain_scale`` scales"""


def add_smpl_humanoid(
    builder: newton.ModelBuilder,
    *,
    gains: str = "morph",
    xform: wp.transform | None = None,
    spec: HumanoidSpec | None = None,
    velocity_targets: bool = False,
    toe_gain_scale: float = 1.0,
) -> HumanoidLayout:
    """Add the SMPL humanoid to ``builder`` in SMPL body order, with PD drives on every hinge.

    Args:
        builder: a Z-up ``newton.ModelBuilder``.
        gains: PD gain table, ``"morph"`` or ``"phc"`` (see :mod:`morph_warp.sim.pd_gains`).
        xform: transform applied to the standing rest pose (world frame); default identity, which
            puts the soles on z = 0.
        spec: humanoid description (default: :func:`load_humanoid_spec` of the bundled file).
        velocity_targets: drive each hinge with ``JointTargetMode.POSITION_VELOCITY`` (torque
            ``kp (q_target - q) + kd (qd_target - qd)``, the damping towards ``control.joint_target_qd``;
            SolverMuJoCo makes two actuators per DoF) instead of ``POSITION`` (``kp (q_target - q) - kd qd``).
            With zero velocity targets the two give the same torque.
        toe_gain_scale: factor (> 0) on both gains of the two toe joints (SMPL's left/right_foot; see
            ``EnvConfig.toe_gain_scale``).

    Returns:
        The :class:`HumanoidLayout` of the added humanoid.
    """
    if not toe_gain_scale > 0:
        raise ValueError(f"toe_gain_scale must be > 0, got {toe_gain_scale}")
    spec = spec if spec is not None else load_humanoid_spec()
    kp, kd = pd_gains(gains)
    toes = [spec.names.index(name) for name in TOE_BODIES]
    kp[toes] *= float(toe_gain_scale)
    kd[toes] *= float(toe_gain_scale)
    n = spec.body_count
    base = wp.transform_identity() if xform is None else wp.transform(*xform)
    body_start, joint_start, shape_start = builder.body_count, builder.joint_count, builder.shape_count
    coord_start, dof_start = builder.joint_coord_count, builder.joint_dof_count

    # rest-pose body positions relative to the root, world-aligned frames
    rel = np.zeros((n, 3))
    for j in range(1, n):
        rel[j] = rel[spec.parents[j]] + spec.body_pos[j]
    root = wp.transform(wp.vec3(*spec.body_pos[0]), wp.quat_identity())
    root = base * root

    newton.solvers.SolverMuJoCo.register_custom_attributes(builder)
    limit_ke, limit_kd = builder.default_joint_cfg.limit_ke, builder.default_joint_cfg.limit_kd
    limit_attributes = {
        "mujoco:solreflimit_mode": dict.fromkeys(range(3), SOLREF_MODE_MJCF_DEFAULT),
        "mujoco:solreflimit_gain_baseline": dict.fromkeys(range(3), wp.vec2(limit_ke, limit_kd)),
    }
    mode = newton.JointTargetMode.POSITION_VELOCITY if velocity_targets else newton.JointTargetMode.POSITION
    bodies, joints = [], []
    unit = (wp.vec3(1.0, 0.0, 0.0), wp.vec3(0.0, 1.0, 0.0), wp.vec3(0.0, 0.0, 1.0))
    for j in range(n):
        name = spec.names[j]
        xf = root * wp.transform(wp.vec3(*rel[j]), wp.quat_identity())
        b = builder.add_link(xform=xf, label=name)
        bodies.append(b)
        parent = int(spec.parents[j])
        if parent < 0:
            joints.append(builder.add_joint_free(b, label=f"{name}_root"))
        else:
            axes = [
                newton.ModelBuilder.JointDofConfig(
                    axis=unit[int(spec.hinge_axes[j, k])],
                    limit_lower=float(spec.hinge_limits[j, k, 0]),
                    limit_upper=float(spec.hinge_limits[j, k, 1]),
                    limit_ke=limit_ke,
                    limit_kd=limit_kd,
                    armature=float(spec.armature[j, k]),
                    target_ke=float(kp[j]),
                    target_kd=float(kd[j]),
                    actuator_mode=mode,
                )
                for k in range(3)
            ]
            joints.append(
                builder.add_joint_d6(
                    bodies[parent],
                    b,
                    angular_axes=axes,
                    parent_xform=wp.transform(wp.vec3(*spec.body_pos[j]), wp.quat_identity()),
                    child_xform=wp.transform_identity(),
                    label=name,
                    custom_attributes=limit_attributes,
                )
            )
        shapes = spec.shapes
        for s in np.nonzero(shapes.body == j)[0]:
            x, y, z, w = shapes.quat[s]
            shape_xf = wp.transform(wp.vec3(*shapes.pos[s]), wp.quat(x, y, z, w))
            cfg = _shape_cfg(builder, spec.density[s], spec.friction[s])
            size = shapes.size[s]
            kind = int(shapes.kind[s])
            label = f"{name}/{shapes.names[s]}"
            if kind == SPHERE:
                builder.add_shape_sphere(b, xform=shape_xf, radius=float(size[0]), cfg=cfg, label=label)
            elif kind == CAPSULE:
                builder.add_shape_capsule(
                    b, xform=shape_xf, radius=float(size[0]), half_height=float(size[1]), cfg=cfg, label=label
                )
            elif kind == BOX:
                builder.add_shape_box(
                    b, xform=shape_xf, hx=float(size[0]), hy=float(size[1]), hz=float(size[2]), cfg=cfg, label=label
                )
            else:
                raise ValueError(f"shape {shapes.names[s]!r} has unknown kind {kind}")
    builder.add_articulation(joints, label="smpl_humanoid")
    shape_end = builder.shape_count

    hinge_body = np.repeat(np.arange(1, n), 3)
    hinge_axis = spec.hinge_axes[1:].reshape(-1)
    rest_q = np.zeros(joint_coords.JOINT_COORD_COUNT)
    rest_q[:3] = np.asarray(root.p)
    rest_q[3:7] = np.asarray(root.q)
    layout = HumanoidLayout(
        body_names=tuple(spec.names),
        body_start=body_start,
        joint_start=joint_start,
        shape_start=shape_start,
        coord_start=coord_start,
        dof_start=dof_start,
        body_count=n,
        joint_coord_count=builder.joint_coord_count - coord_start,
        joint_dof_count=builder.joint_dof_count - dof_start,
        shape_count=shape_end - shape_start,
        hinge_coord_start=joint_coords.ROOT_COORD_COUNT,
        hinge_dof_start=joint_coords.ROOT_DOF_COUNT,
        hinge_axes=spec.hinge_axes.copy(),
        hinge_body=hinge_body,
        hinge_axis=hinge_axis,
        hinge_names=tuple(f"{spec.names[b]}_{AXIS_NAMES[a]}" for b, a in zip(hinge_body, hinge_axis)),
        hinge_lower=spec.hinge_limits[1:, :, 0].reshape(-1).copy(),
        hinge_upper=spec.hinge_limits[1:, :, 1].reshape(-1).copy(),
        dof_kp=np.concatenate([np.zeros(joint_coords.ROOT_DOF_COUNT), np.repeat(kp[1:], 3)]),
        dof_kd=np.concatenate([np.zeros(joint_coords.ROOT_DOF_COUNT), np.repeat(kd[1:], 3)]),
        rest_joint_q=rest_q,
        total_mass_kg=spec.total_mass_kg,
    )
    counts = (layout.joint_coord_count, layout.joint_dof_count)
    if counts != (joint_coords.JOINT_COORD_COUNT, joint_coords.JOINT_DOF_COUNT):
        raise RuntimeError(
            f"unexpected humanoid layout: {layout.joint_coord_count} coordinates, {layout.joint_dof_count} DoFs"
        )
    return layout


@dataclass
class HumanoidWorlds:
    """N replicated humanoid worlds on a ground plane, with their solver and double-buffered state.

    Attributes:
        model: the finalized ``newton.Model`` (world ``w`` holds bodies ``w*24 .. w*24+23``, SMPL order).
        solver: the ``newton.solvers.SolverMuJoCo`` built on it.
        layout: the humanoid's layout within one world (see :class:`HumanoidLayout`).
        world_count: N.
        state_0, state_1: two ``newton.State`` buffers (state_0 holds the rest pose after FK).
        control: a ``newton.Control`` whose ``joint_target_q`` holds the rest pose.
    """

    model: newton.Model
    solver: object
    layout: HumanoidLayout
    world_count: int
    state_0: newton.State
    state_1: newton.State
    control: newton.Control

    def step(self, dt: float, substeps: int = 1) -> None:
        """Advance all worlds by ``substeps`` solver steps of ``dt`` seconds each (state_0 holds the result)."""
        for _ in range(substeps):
            self.state_0.clear_forces()
            self.solver.step(self.state_0, self.state_1, self.control, None, dt)
            self.state_0, self.state_1 = self.state_1, self.state_0


SHARED_COLLISION_FIELDS = ("geom_aabb", "geom_rbound", "geom_margin", "geom_gap", "pair_margin", "pair_gap")
"""MuJoCo Warp model arrays that SolverMuJoCo batches by world and MuJoCo Warp's NxN broadphase kernel is
specialised on by their leading size (``collision_driver._nxn_broadphase``): with one row per world, every new
world count compiles that kernel anew (5 s on a 2-core CPU, once per machine and world count;
benchmarks/RESULTS.md). Shared rows keep it one kernel. (The pair arrays are empty: no explicit contact pairs.)"""


def share_identical_collision_rows(solver, world_count: int) -> tuple[str, ...]:
    """One row of each :data:`SHARED_COLLISION_FIELDS` array for all worlds, where every world's row is equal.

    MuJoCo Warp reads a (1, ngeom, ...) model array as shared by every world, the layout of an unbatched model,
    so the simulation is the same (``tests/test_humanoid.py`` checks it bit for bit). Valid while these shape
    properties are not changed per world afterwards (``solver.notify_model_changed`` with shape flags would write
    one row per world) and MuJoCo computes the contacts (SolverMuJoCo's Newton-contact path reads them by world);
    this package does neither. Returns the fields replaced (none for one world or rows that differ)."""
    m = solver.mjw_model
    if world_count < 2 or not getattr(solver, "_use_mujoco_contacts", True):
        return ()
    shared = []
    for name in SHARED_COLLISION_FIELDS:
        arr = getattr(m, name, None)
        if arr is None or arr.ndim < 2 or arr.shape[0] != world_count:
            continue
        rows = arr.numpy()
        if not np.array_equal(rows, np.broadcast_to(rows[:1], rows.shape)):
            continue
        setattr(m, name, wp.array(rows[:1], dtype=arr.dtype, device=arr.device))
        shared.append(name)
    return tuple(shared)


def solimp_vector(values: Sequence[float]) -> np.ndarray:
    """MuJoCo's solimp (dmin, dmax, width, midpoint, power) as a (5,) float32 array from 3 or 5 values.

    The impedance d of a contact grows from ``dmin`` at no penetration to ``dmax`` at ``width`` metres of it (MuJoCo's
    soft constraints: nearer 1 is harder). Three values keep MuJoCo's midpoint 0.5 and power 2.

    Raises:
        ValueError: not 3 or 5 values, dmin or dmax outside (0, 1), dmin > dmax, width <= 0, midpoint outside (0, 1)
            or power < 1.
    """
    v = [float(x) for x in values]
    if not all(math.isfinite(x) for x in v):
        raise ValueError(f"solimp values must be finite, got {values!r}")
    if len(v) == 3:
        v += [0.5, 2.0]
    if len(v) != 5:
        raise ValueError(f"solimp takes 3 or 5 values (dmin dmax width [midpoint power]), got {len(v)}")
    dmin, dmax, width, midpoint, power = v
    if not (0.0 < dmin <= dmax < 1.0):
        raise ValueError(f"solimp needs 0 < dmin <= dmax < 1, got dmin {dmin:g}, dmax {dmax:g}")
    if not width > 0.0 or not 0.0 < midpoint < 1.0 or not power >= 1.0:
        raise ValueError(f"solimp needs width > 0, 0 < midpoint < 1 and power >= 1, got {width:g}, {midpoint:g}, {power:g}")
    return np.array(v, np.float32)


def build_humanoid_worlds(
    world_count: int,
    *,
    device=None,
    gains: str = "morph",
    spec: HumanoidSpec | None = None,
    solver_options: dict | None = None,
    floor_height_m: float = 0.0,
    velocity_targets: bool = False,
    share_collision_rows: bool = True,
    contact_timeconst_s: float | None = None,
    dense_mass_factor: bool = True,
    contact_solimp: Sequence[float] = (),
    toe_gain_scale: float = 1.0,
) -> HumanoidWorlds:
    """Replicate the humanoid into ``world_count`` worlds over a ground plane and build SolverMuJoCo.

    Each world starts in the rest pose standing on z = 0 with PD targets at the rest pose. Works on
    CPU and CUDA devices (``device=None``: Warp's default device).

    Args:
        world_count: number of worlds N >= 1.
        device: Warp device for the model and solver.
        gains: PD gain table (``"morph"`` or ``"phc"``).
        spec: humanoid description (default: the bundled file).
        solver_options: keyword arguments for ``newton.solvers.SolverMuJoCo``, over
            :data:`DEFAULT_SOLVER_OPTIONS`.
        floor_height_m: height of the ground plane (metres); see ``EnvConfig.floor_height_m``.
        velocity_targets: see :func:`add_smpl_humanoid`.
        share_collision_rows: replace the per-world copies of the arrays in :data:`SHARED_COLLISION_FIELDS` by one row
            that every world reads (:func:`share_identical_collision_rows`); False keeps SolverMuJoCo's layout.
        contact_timeconst_s: time constant t of every contact shape (the humanoid's and the plane's), seconds: shape
            stiffness ke = 1 / t^2 and damping kd = 2 / t, which SolverMuJoCo turns into solref (t, 1); see
            ``EnvConfig.contact_timeconst_s``. None: Newton's shape defaults (ke 2500, kd 100: t = 0.02 s).
        dense_mass_factor: factorise the humanoid's mass matrix with one dense tile Cholesky instead of MuJoCo Warp's
            sparse LDL (:func:`dense_mass_factorization`, launched with :data:`DENSE_FACTOR_BLOCK_DIM` threads a
            world); the same physics, faster on CPU and on an H100 (``EnvConfig.dense_mass_factor``).
        contact_solimp: MuJoCo's contact impedance (dmin, dmax, width[, midpoint, power]) of every shape, the
            humanoid's and the plane's (:func:`solimp_vector`; ``EnvConfig.contact_solimp``). Empty: MuJoCo's default
            (0.9, 0.95, 0.001, 0.5, 2).
        toe_gain_scale: see :func:`add_smpl_humanoid` (``EnvConfig.toe_gain_scale``).
    """
    if world_count < 1:
        raise ValueError(f"world_count must be >= 1, got {world_count}")
    if contact_timeconst_s is not None and not contact_timeconst_s > 0:
        raise ValueError(f"contact_timeconst_s must be > 0, got {contact_timeconst_s}")
    template, scene = newton.ModelBuilder(), newton.ModelBuilder()
    if contact_timeconst_s is not None:
        for builder in (template, scene):  # the humanoid's shapes copy the template's default, the plane the scene's
            builder.default_shape_cfg.ke = 1.0 / float(contact_timeconst_s) ** 2
            builder.default_shape_cfg.kd = 2.0 / float(contact_timeconst_s)
    layout = add_smpl_humanoid(template, gains=gains, spec=spec, velocity_targets=velocity_targets,
                               toe_gain_scale=toe_gain_scale)
    scene.replicate(template, copy_count=world_count)
    scene.add_ground_plane(height=float(floor_height_m))
    model = scene.finalize(device=device)
    if len(contact_solimp):
        # SolverMuJoCo reads every shape's impedance from this model attribute when it builds the MuJoCo model
        model.mujoco.geom_solimp.assign(np.tile(solimp_vector(contact_solimp), (model.shape_count, 1)))
    with warnings.catch_warnings():
        # Our SMPL body order is not depth first, which SolverMuJoCo flags as a possible source of
        # diverging kinematics; it maps bodies and DoFs correctly (tests/test_humanoid.py checks the
        # solver against eval_fk and against add_mjcf's depth-first model of the same file).
        warnings.filterwarnings("ignore", message="Joint order is not in depth-first topological order")
        # one tree per world, so its block of the mass matrix has all its DoFs; 0 keeps MuJoCo Warp's limit (but
        # still takes the lock, so that no dense build in another thread changes it under this one)
        with dense_mass_factorization(layout.joint_dof_count if dense_mass_factor else 0):
            solver = newton.solvers.SolverMuJoCo(model, **{**DEFAULT_SOLVER_OPTIONS, **(solver_options or {})})
    if dense_mass_factor:
        set_dense_factor_threads(solver, DENSE_FACTOR_BLOCK_DIM)
    if share_collision_rows:
        share_identical_collision_rows(solver, world_count)
    state_0, state_1 = model.state(), model.state()
    control = model.control()
    rest = np.tile(layout.rest_joint_q.astype(np.float32), world_count)
    control.joint_target_q.assign(rest)
    newton.eval_fk(model, model.joint_q, model.joint_qd, state_0)
    return HumanoidWorlds(model, solver, layout, world_count, state_0, state_1, control)
