"""The SMPL humanoid: shape table, MJCF asset, PD gains, Newton model in SMPL order, standing on CPU."""

import time

import numpy as np
import pytest

from morph_warp.assets import asset_path
from morph_warp.motion import quat
from morph_warp.motion.body_shapes import BOX, CAPSULE, SPHERE, build_smpl_body_shapes, smpl_body_shapes
from morph_warp.motion.skeleton import Skeleton, smpl_skeleton
from morph_warp.motion.surface import shape_lowest_points
from morph_warp.sim import humanoid_asset as ha
from morph_warp.sim.pd_gains import pd_gains

NAMES = smpl_skeleton().names
WORLDS = 2


def _rest_bodies(skeleton, root=None):
    p = skeleton.rest_positions()
    if root is not None:
        p = p - p[0] + root
    return np.concatenate([p, np.tile([0.0, 0.0, 0.0, 1.0], (len(p), 1))], axis=-1)[None]


# --- shape table and asset (numpy only) ------------------------------------------------------------


def test_shape_tables_are_shared_per_skeleton_and_read_only():
    sk = smpl_skeleton()
    assert smpl_body_shapes() is smpl_body_shapes(sk)
    tall = Skeleton(sk.names, sk.parents.copy(), sk.offsets * 1.1)
    shapes, built = smpl_body_shapes(tall), build_smpl_body_shapes(tall)
    assert shapes is not smpl_body_shapes(sk) and shapes is smpl_body_shapes(Skeleton(tall.names, tall.parents, tall.offsets.copy()))
    for field in ("body", "kind", "pos", "quat", "size", "foot"):
        np.testing.assert_array_equal(getattr(shapes, field), getattr(built, field))
        assert not getattr(shapes, field).flags.writeable
    assert not np.allclose(shapes.size, smpl_body_shapes(sk).size)


def test_shapes_soles_are_flat_and_lowest():
    sk = smpl_skeleton()
    shapes = smpl_body_shapes(sk)
    assert shapes.count == 24 and list(shapes.body) == list(range(24))
    assert list(shapes.foot) == [7, 10, 8, 11]
    assert all(shapes.kind[i] == BOX for i in shapes.foot)
    assert all(shapes.kind[NAMES.index(n)] == SPHERE for n in ("head", "left_hand", "right_hand", "pelvis"))
    assert shapes.kind[NAMES.index("left_hip")] == CAPSULE
    low = shape_lowest_points(shapes, _rest_bodies(sk))[0, :, 2]
    sole = low[shapes.foot]
    np.testing.assert_allclose(sole, sole[0], atol=1e-12)  # one flat plane
    others = np.delete(low, shapes.foot)
    assert others.min() > sole[0] + 0.03  # the soles are the lowest points by a margin
    # the foot boxes are axis aligned: flat bottoms
    np.testing.assert_allclose(shapes.quat[shapes.foot], np.tile([0, 0, 0, 1.0], (4, 1)))
    # realistic radii (metres)
    r = {n: shapes.size[NAMES.index(n), 0] for n in NAMES}
    assert 0.06 <= r["left_hip"] <= 0.07 and 0.045 <= r["left_knee"] <= 0.055
    assert 0.04 <= r["left_shoulder"] <= 0.05 and 0.035 <= r["left_elbow"] <= 0.045
    assert all(0.09 <= r[n] <= 0.11 for n in ("spine1", "spine2", "spine3")) and r["head"] == pytest.approx(0.1)


def test_capsules_follow_the_bones():
    sk = smpl_skeleton()
    shapes = smpl_body_shapes(sk)
    for body, child in (("left_hip", "left_knee"), ("right_elbow", "right_wrist"), ("spine1", "spine2")):
        b = NAMES.index(body)
        bone = sk.offsets[NAMES.index(child)]
        axis = quat.rotate(shapes.quat[b], [0.0, 0.0, 1.0])
        np.testing.assert_allclose(axis, bone / np.linalg.norm(bone), atol=1e-12)
        # the centre lies on the bone
        centre = shapes.pos[b]
        np.testing.assert_allclose(np.cross(centre, bone), 0.0, atol=1e-12)


def test_asset_file_equals_generator_output():
    assert asset_path("smpl_humanoid.xml").read_text() == ha.humanoid_mjcf()


def test_spec_round_trips_through_the_file():
    spec = ha.humanoid_spec()
    back = ha.parse_humanoid_mjcf(ha.spec_to_mjcf(spec))
    assert back.names == spec.names and back.shapes.names == spec.shapes.names
    for field in ("parents", "body_pos", "hinge_axes", "hinge_limits", "armature", "friction"):
        np.testing.assert_allclose(getattr(back, field), getattr(spec, field), atol=1e-9, err_msg=field)
    np.testing.assert_allclose(back.density, spec.density, rtol=1e-9)
    for field in ("body", "kind", "pos", "quat", "size", "foot"):
        np.testing.assert_allclose(getattr(back.shapes, field), getattr(spec.shapes, field), atol=1e-9, err_msg=field)
    assert back.total_mass_kg == pytest.approx(70.0, rel=1e-6)


def test_native_mujoco_loads_the_asset():
    mujoco = pytest.importorskip("mujoco")
    m = mujoco.MjModel.from_xml_path(str(asset_path("smpl_humanoid.xml")))
    assert (m.nbody, m.nq, m.nv) == (25, 76, 75)  # world + 24 bodies; free joint + 69 hinges
    assert m.body_mass.sum() == pytest.approx(70.0, rel=1e-6)
    # geoms never collide with each other, only with a default (contype = conaffinity = 1) floor
    assert all(m.geom_contype[g] & m.geom_conaffinity[h] == 0 for g in range(m.ngeom) for h in range(m.ngeom))
    assert all(m.geom_contype[g] & 1 for g in range(m.ngeom))


def test_asset_stands_on_the_floor_and_limits_are_sane():
    spec = ha.parse_humanoid_mjcf(asset_path("smpl_humanoid.xml").read_text())
    low = shape_lowest_points(spec.shapes, _rest_bodies(smpl_skeleton(), spec.body_pos[0]))[0, :, 2]
    assert low.min() == pytest.approx(0.0, abs=1e-9)
    lo, hi = spec.hinge_limits[1:, :, 0], spec.hinge_limits[1:, :, 1]
    assert np.all(lo < 0.0) and np.all(hi > 0.0)  # the rest pose is inside every range
    knee = NAMES.index("left_knee")
    k = list(spec.hinge_axes[knee]).index(0)
    assert spec.hinge_limits[knee, k, 1] > 2.0 and spec.hinge_limits[knee, k, 0] > -0.2  # flexes one way
    # left/right mirror: x ranges equal, y and z ranges negated and swapped
    for n in ("hip", "shoulder", "elbow", "wrist"):
        left, right = ha.joint_ranges(f"left_{n}"), ha.joint_ranges(f"right_{n}")
        np.testing.assert_allclose(right[0], left[0])
        np.testing.assert_allclose(right[1:], -left[1:, ::-1])


def test_pd_gain_tables():
    kp, kd = pd_gains("morph")
    expect = {
        "left_hip": 500, "right_knee": 500, "left_ankle": 400, "left_foot": 200, "spine2": 1000, "neck": 100,
        "head": 100, "right_collar": 400, "left_shoulder": 400, "left_elbow": 300, "right_wrist": 100, "left_hand": 100,
    }
    for name, value in expect.items():
        assert kp[NAMES.index(name)] == value and kd[NAMES.index(name)] == value / 10
    assert kp[0] == 0 and kd[0] == 0
    kp, kd = pd_gains("phc")
    assert kp[NAMES.index("left_ankle")] == 800 and kp[NAMES.index("left_foot")] == 500
    assert kp[NAMES.index("left_elbow")] == 500 and kp[NAMES.index("left_wrist")] == 300
    with pytest.raises(ValueError, match="unknown PD gain table"):
        pd_gains("nope")


# --- Newton ------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def newton_mods():
    wp = pytest.importorskip("warp")
    wp.config.enable_backward = False
    newton = pytest.importorskip("newton")
    return wp, newton


@pytest.fixture(scope="module")
def worlds(newton_mods):
    from morph_warp.sim.humanoid import build_humanoid_worlds

    return build_humanoid_worlds(WORLDS, device="cpu", gains="phc")


def _fresh_state(worlds, newton, joint_q):
    state = worlds.model.state()
    state.joint_q.assign(np.asarray(joint_q, dtype=np.float32).reshape(-1))
    state.joint_qd.zero_()
    newton.eval_fk(worlds.model, state.joint_q, state.joint_qd, state)
    return state


def _run(worlds, state_0, control, steps, dt=1.0 / 120.0, on_step=None):
    model = worlds.model
    state_1 = model.state()
    for i in range(steps):
        state_0.clear_forces()
        worlds.solver.step(state_0, state_1, control, None, dt)
        state_0, state_1 = state_1, state_0
        if on_step is not None:
            on_step(i, state_0)
    return state_0


def test_add_mjcf_loads_the_asset(newton_mods):
    """Newton's own MJCF importer reads the file: 24 bodies with the SMPL names, ~70 kg."""
    _, newton = newton_mods
    builder = newton.ModelBuilder()
    builder.add_mjcf(str(asset_path("smpl_humanoid.xml")))
    assert builder.body_count == 24
    assert sorted(label.split("/")[-1] for label in builder.body_label) == sorted(NAMES)
    assert 60.0 <= sum(builder.body_mass) <= 80.0
    assert builder.joint_coord_count == 76 and builder.joint_dof_count == 75


def test_model_is_in_smpl_order(worlds, newton_mods):
    model, layout = worlds.model, worlds.layout
    assert model.body_count == 24 * WORLDS
    labels = list(model.body_label)
    for w in range(WORLDS):
        assert tuple(labels[24 * w : 24 * (w + 1)]) == NAMES
    assert layout.body_names == NAMES and layout.body_count == 24
    assert (layout.joint_coord_count, layout.joint_dof_count) == (76, 75)
    assert model.joint_coord_count == 76 * WORLDS and model.joint_dof_count == 75 * WORLDS
    # every body sits at its skeleton position of the standing rest pose
    spec = ha.parse_humanoid_mjcf(asset_path("smpl_humanoid.xml").read_text())
    body_q = worlds.state_0.body_q.numpy().reshape(WORLDS, 24, 7)
    np.testing.assert_allclose(body_q, np.repeat(_rest_bodies(smpl_skeleton(), spec.body_pos[0]), WORLDS, 0), atol=1e-6)
    # shape j is SMPL body j's shape from the table
    shapes = smpl_body_shapes()
    shape_body = model.shape_body.numpy()[: 24 * WORLDS].reshape(WORLDS, 24)
    np.testing.assert_array_equal(shape_body, np.arange(24 * WORLDS).reshape(WORLDS, 24))
    np.testing.assert_allclose(model.shape_scale.numpy()[:24], shapes.size, atol=1e-6)
    np.testing.assert_allclose(model.shape_transform.numpy()[:24, :3], shapes.pos, atol=1e-6)
    # the pelvis's centre of mass is its origin, so the free joint's COM velocity is the root's velocity
    np.testing.assert_allclose(model.body_com.numpy()[0], 0.0, atol=1e-7)
    mass = model.body_mass.numpy().reshape(WORLDS, 24).sum(axis=1)
    np.testing.assert_allclose(mass, layout.total_mass_kg, rtol=1e-5)
    assert 60.0 <= layout.total_mass_kg <= 80.0


def test_pd_gains_and_limits_per_dof(worlds, newton_mods):
    _, newton = newton_mods
    model, layout = worlds.model, worlds.layout
    kp, kd = pd_gains("phc")
    np.testing.assert_allclose(layout.dof_kp[6:], np.repeat(kp[1:], 3))
    np.testing.assert_allclose(model.joint_target_ke.numpy()[:75], layout.dof_kp, rtol=1e-6)
    np.testing.assert_allclose(model.joint_target_kd.numpy()[:75], layout.dof_kd, rtol=1e-6)
    mode = model.joint_target_mode.numpy()[:75]
    assert np.all(mode[6:] == int(newton.JointTargetMode.POSITION))
    assert np.all(mode[:6] == int(newton.JointTargetMode.NONE))
    np.testing.assert_allclose(model.joint_limit_lower.numpy()[6:75], layout.hinge_lower, atol=1e-6)
    np.testing.assert_allclose(model.joint_limit_upper.numpy()[6:75], layout.hinge_upper, atol=1e-6)
    np.testing.assert_allclose(model.joint_armature.numpy()[6:75], 0.02, atol=1e-7)
    axis = model.joint_axis.numpy()[6:75]
    np.testing.assert_allclose(axis, np.eye(3)[layout.hinge_axis], atol=1e-7)
    assert layout.hinge_names[:3] == ("left_hip_x", "left_hip_y", "left_hip_z")
    j = NAMES.index("left_shoulder")
    assert layout.hinge_names[3 * (j - 1) : 3 * j] == ("left_shoulder_z", "left_shoulder_x", "left_shoulder_y")


def test_solver_state_matches_newton_kinematics(worlds, newton_mods):
    """SolverMuJoCo maps our (non depth-first) body and joint order correctly back to Newton."""
    _, newton = newton_mods
    layout = worlds.layout
    rng = np.random.default_rng(5)
    q = np.tile(layout.rest_joint_q, (WORLDS, 1))
    q[:, 2] += 0.3
    q[:, 7:] = rng.uniform(0.5 * layout.hinge_lower, 0.5 * layout.hinge_upper, size=(WORLDS, 69))
    state = _fresh_state(worlds, newton, q)
    before = state.body_q.numpy().copy()
    after = _run(worlds, state, worlds.control, 1, dt=1e-6)
    np.testing.assert_allclose(after.body_q.numpy(), before, atol=1e-5)
    np.testing.assert_allclose(after.joint_q.numpy().reshape(WORLDS, 76), q, atol=1e-5)


def test_pd_targets_drive_the_named_hinges(worlds, newton_mods):
    wp, newton = newton_mods
    layout = worlds.layout
    q = np.tile(layout.rest_joint_q, (WORLDS, 1))
    state = _fresh_state(worlds, newton, q)
    targets = {"left_elbow_z": -1.0, "right_knee_x": 0.5, "left_shoulder_y": 0.6}
    target_q = q.copy()
    for name, value in targets.items():
        target_q[:, 7 + layout.hinge_names.index(name)] = value
    control = worlds.model.control()
    control.joint_target_q.assign(target_q.astype(np.float32).reshape(-1))
    out = _run(worlds, state, control, 90).joint_q.numpy().reshape(WORLDS, 76)
    for name, value in targets.items():
        np.testing.assert_allclose(out[:, 7 + layout.hinge_names.index(name)], value, atol=0.05, err_msg=name)
    others = np.ones(69, dtype=bool)
    others[[layout.hinge_names.index(n) for n in targets]] = False
    assert np.abs(out[:, 7:][:, others]).max() < 0.3


@pytest.fixture(scope="module")
def mjcf_reference(worlds, newton_mods):
    """Newton's add_mjcf of the same file (depth-first body order), same PD gains, its own SolverMuJoCo.

    Returns (model, solver, body_of, coord_of): the add_mjcf body index of each SMPL body and the
    add_mjcf ``joint_q`` index of each of our 76 coordinates.
    """
    _, newton = newton_mods
    layout = worlds.layout
    template = newton.ModelBuilder()
    template.add_mjcf(str(asset_path("smpl_humanoid.xml")))
    names = [label.split("/")[-1] for label in template.body_label]
    body_of = np.array([names.index(n) for n in NAMES])
    joint_of = [list(template.joint_child).index(b) for b in body_of]
    coord_of = list(range(7))
    for j in range(1, 24):
        start_q, start_qd = template.joint_q_start[joint_of[j]], template.joint_qd_start[joint_of[j]]
        coord_of += [start_q + k for k in range(3)]
        for k in range(3):
            d = start_qd + k
            template.joint_target_ke[d] = float(layout.dof_kp[6 + 3 * (j - 1) + k])
            template.joint_target_kd[d] = float(layout.dof_kd[6 + 3 * (j - 1) + k])
            template.joint_target_mode[d] = int(newton.JointTargetMode.POSITION)
    scene = newton.ModelBuilder()
    scene.replicate(template, copy_count=WORLDS)
    scene.add_ground_plane()
    model = scene.finalize(device="cpu")
    solver = newton.solvers.SolverMuJoCo(model)
    return model, solver, body_of, np.array(coord_of)


def test_compiled_mujoco_model_equals_add_mjcf(worlds, mjcf_reference):
    """SolverMuJoCo compiles our SMPL-order model and add_mjcf's model into the same MuJoCo model."""
    from morph_warp.sim.humanoid import SHARED_COLLISION_FIELDS

    ours, theirs = worlds.solver.mjw_model, mjcf_reference[1].mjw_model
    fields = (
        "body_parentid", "body_pos", "body_mass", "body_inertia", "body_ipos", "jnt_type", "jnt_bodyid", "jnt_axis",
        "jnt_range", "jnt_limited", "jnt_solref", "jnt_solimp", "dof_armature", "dof_damping", "geom_type",
        "geom_bodyid", "geom_size", "geom_pos", "geom_quat", "geom_friction", "geom_solref", "geom_margin", "geom_gap",
        "geom_contype", "geom_conaffinity", "actuator_trnid", "actuator_gainprm", "actuator_biasprm", "nexclude",
    )
    for name in fields:
        a, b = getattr(ours, name), getattr(theirs, name)
        a = a.numpy() if hasattr(a, "numpy") else np.asarray(a)
        b = b.numpy() if hasattr(b, "numpy") else np.asarray(b)
        if name in SHARED_COLLISION_FIELDS:  # ours is one row that every world reads (share_identical_collision_rows)
            assert a.shape[0] == 1
            a = np.broadcast_to(a, b.shape)
        np.testing.assert_allclose(a, b, atol=1e-6, err_msg=name)
    assert ours.nbody == 25 and ours.nu == 69  # world + 24 bodies; one actuator per hinge


def test_same_dynamics_as_add_mjcf(worlds, mjcf_reference, newton_mods):
    """Our SMPL-order build and add_mjcf's depth-first build of the same file simulate alike."""
    _, newton = newton_mods
    model, solver, body_of, coord_of = mjcf_reference
    layout = worlds.layout
    rng = np.random.default_rng(6)
    q = np.tile(layout.rest_joint_q, (WORLDS, 1))
    q[:, 2] += 0.05
    q[:, 7:] = rng.uniform(0.3 * layout.hinge_lower, 0.3 * layout.hinge_upper, size=(WORLDS, 69))
    q_mjcf = np.zeros_like(q)
    q_mjcf[:, coord_of] = q
    ours = _fresh_state(worlds, newton, q)
    control = worlds.model.control()
    control.joint_target_q.assign(q.astype(np.float32).reshape(-1))
    theirs_0, theirs_1 = model.state(), model.state()
    theirs_0.joint_q.assign(q_mjcf.astype(np.float32).reshape(-1))
    newton.eval_fk(model, theirs_0.joint_q, theirs_0.joint_qd, theirs_0)
    control_mjcf = model.control()
    control_mjcf.joint_target_q.assign(q_mjcf.astype(np.float32).reshape(-1))
    ours = _run(worlds, ours, control, 60)
    for _ in range(60):
        theirs_0.clear_forces()
        solver.step(theirs_0, theirs_1, control_mjcf, None, 1.0 / 120.0)
        theirs_0, theirs_1 = theirs_1, theirs_0
    a = ours.body_q.numpy().reshape(WORLDS, 24, 7)
    b = theirs_0.body_q.numpy().reshape(WORLDS, 24, 7)[:, body_of]
    assert np.all(a[:, 0, 2] < q[:, 2] - 0.01)  # it fell onto the floor, so contacts took part
    np.testing.assert_allclose(a[..., :3], b[..., :3], atol=1e-4)


def test_stands_for_two_seconds(worlds, newton_mods):
    """PD targets at the rest pose (PHC gains), soles on the floor: 2 s at 60 Hz x 2 substeps."""
    _, newton = newton_mods
    layout = worlds.layout
    q = np.tile(layout.rest_joint_q, (WORLDS, 1))
    state = _fresh_state(worlds, newton, q)
    control = worlds.model.control()
    control.joint_target_q.assign(q.astype(np.float32).reshape(-1))
    start = state.body_q.numpy().reshape(WORLDS, 24, 7).copy()
    pelvis0 = start[:, 0, 2].copy()
    head = NAMES.index("head")
    track = []

    def record(i, s):
        if i % 2 == 1:  # once per 60 Hz frame
            track.append(s.body_q.numpy().reshape(WORLDS, 24, 7)[:, [0, head], 2])

    t0 = time.perf_counter()
    _run(worlds, state, control, 240, dt=1.0 / 120.0, on_step=record)
    wall = time.perf_counter() - t0
    track = np.array(track)  # (120, WORLDS, 2)
    drift = np.abs(track[:, :, 0] - pelvis0).max()
    print(f"\nstand 2 s, {WORLDS} worlds: pelvis drift {1000 * drift:.1f} mm, head min {track[:, :, 1].min():.3f} m, "
          f"wall {wall:.2f} s, mass {layout.total_mass_kg:.2f} kg")
    assert start[0, 0, 2] == pytest.approx(layout.rest_joint_q[2])
    assert drift < 0.05
    assert track[:, :, 1].min() > 1.3


def test_velocity_targets_add_damping_towards_the_target_rate(worlds, newton_mods):
    """``velocity_targets=True`` (two MuJoCo actuators per DoF): with zero velocity targets the humanoid moves as with
    position drives alone; a velocity target on the hinges changes the motion, in the direction of the target."""
    from morph_warp.sim.humanoid import build_humanoid_worlds

    _, newton = newton_mods
    both = build_humanoid_worlds(WORLDS, device="cpu", gains="phc", velocity_targets=True)
    assert both.solver.mjw_model.nu == 2 * worlds.solver.mjw_model.nu
    layout = worlds.layout
    rng = np.random.default_rng(8)
    q = np.tile(layout.rest_joint_q, (WORLDS, 1))
    q[:, 2] += 0.05
    q[:, 7:] = rng.uniform(0.3 * layout.hinge_lower, 0.3 * layout.hinge_upper, size=(WORLDS, 69))
    finals = {}
    for name, w, rate in (("position", worlds, 0.0), ("zero rate", both, 0.0), ("rate", both, 2.0)):
        control = w.model.control()
        control.joint_target_q.assign(q.astype(np.float32).reshape(-1))
        qd = np.zeros((WORLDS, 75), np.float32)
        qd[:, 6:] = rate
        control.joint_target_qd.assign(qd.reshape(-1))
        finals[name] = _run(w, _fresh_state(w, newton, q), control, 30).joint_q.numpy().reshape(WORLDS, 76)
    np.testing.assert_allclose(finals["zero rate"], finals["position"], atol=2e-4)
    moved = finals["rate"][:, 7:] - finals["zero rate"][:, 7:]
    assert np.mean(moved > 0) > 0.9, "a positive target rate pushes most hinges forward"


def _dropped_and_driven(builds, newton, seed: int):
    """The rest pose dropped from 5 cm (the soles hit the floor) and driven to random hinge targets, a different one
    in each world, for 120 solver steps in each of ``builds`` (HumanoidWorlds of WORLDS worlds): (start joint_q, the
    body_q each build ends with)."""
    rng = np.random.default_rng(seed)
    q = np.tile(builds[0].layout.rest_joint_q, (WORLDS, 1)).astype(np.float32)
    q[:, 2] += 0.05
    targets = q + np.concatenate([np.zeros((WORLDS, 7)), rng.normal(0.0, 0.4, (WORLDS, 69))], axis=1).astype(np.float32)
    ends = []
    for w in builds:
        control = w.model.control()
        control.joint_target_q.assign(targets.reshape(-1))
        ends.append(_run(w, _fresh_state(w, newton, q), control, 120).body_q.numpy())
    return q, ends


def test_shared_collision_rows_simulate_as_the_per_world_copies(worlds, newton_mods):
    """The model arrays that MuJoCo Warp's broadphase is compiled for by their leading size are one shared row
    (so a new world count compiles no new kernel), and the worlds fall, collide and are driven exactly as with
    SolverMuJoCo's one row per world: different targets in each world, bit for bit over 120 solver steps."""
    from morph_warp.sim.humanoid import SHARED_COLLISION_FIELDS, build_humanoid_worlds

    _, newton = newton_mods
    copies = build_humanoid_worlds(WORLDS, device="cpu", gains="phc", share_collision_rows=False)
    for name in SHARED_COLLISION_FIELDS:
        assert getattr(worlds.solver.mjw_model, name).shape[0] == 1
        assert getattr(copies.solver.mjw_model, name).shape[0] == WORLDS
    _, ends = _dropped_and_driven((worlds, copies), newton, seed=3)
    assert np.abs(ends[0].reshape(WORLDS, 24, 7)[0] - ends[0].reshape(WORLDS, 24, 7)[1]).max() > 1e-3  # worlds differ
    np.testing.assert_array_equal(ends[0], ends[1])


def test_contact_timeconst_sets_every_contact_shape_and_its_solref(worlds):
    """t gives every shape (the humanoid's and the plane's) ke = 1 / t^2, kd = 2 / t, which SolverMuJoCo reads as
    solref (t, 1); without it the shapes keep Newton's defaults (ke 2500, kd 100: t = 0.02 s) exactly."""
    from morph_warp.sim.humanoid import build_humanoid_worlds

    stiff = build_humanoid_worlds(1, device="cpu", gains="phc", contact_timeconst_s=0.01)
    np.testing.assert_allclose(stiff.model.shape_material_ke.numpy(), 1e4, rtol=1e-6)
    np.testing.assert_allclose(stiff.model.shape_material_kd.numpy(), 200.0, rtol=1e-6)
    solref = stiff.solver.mjw_model.geom_solref.numpy().reshape(-1, 2)
    np.testing.assert_allclose(solref, np.tile([0.01, 1.0], (len(solref), 1)), rtol=1e-5)
    np.testing.assert_array_equal(worlds.model.shape_material_ke.numpy(), 2500.0)
    np.testing.assert_array_equal(worlds.model.shape_material_kd.numpy(), 100.0)
    with pytest.raises(ValueError, match="contact_timeconst_s"):
        build_humanoid_worlds(1, device="cpu", contact_timeconst_s=0.0)


def test_solimp_vector_pads_and_checks_its_values():
    from morph_warp.sim.humanoid import solimp_vector

    np.testing.assert_allclose(solimp_vector((0.99, 0.999, 0.001)), [0.99, 0.999, 0.001, 0.5, 2.0], rtol=1e-6)
    np.testing.assert_allclose(solimp_vector([0.9, 0.95, 0.002, 0.3, 3]), [0.9, 0.95, 0.002, 0.3, 3.0], rtol=1e-6)
    for bad in ((0.9, 0.95), (0.0, 0.9, 0.001), (0.9, 1.0, 0.001), (0.95, 0.9, 0.001), (0.9, 0.95, 0.0),
                (0.9, 0.95, float("inf")), (0.9, 0.95, 0.001, 0.5, float("inf")),
                (0.9, 0.95, 0.001, 1.0, 2.0), (0.9, 0.95, 0.001, 0.5, 0.5)):
        with pytest.raises(ValueError, match="solimp"):
            solimp_vector(bad)


def test_contact_solimp_reaches_every_geom_and_its_absence_keeps_mujocos(worlds):
    """contact_solimp reaches every MuJoCo geom (the humanoid's and the plane's); without it they keep MuJoCo's
    (0.9, 0.95, 0.001, 0.5, 2); a bad one is refused before the solver is built."""
    from morph_warp.sim.humanoid import build_humanoid_worlds

    hard = build_humanoid_worlds(1, device="cpu", gains="phc", contact_solimp=(0.99, 0.999, 0.001))
    geom_solimp = hard.solver.mjw_model.geom_solimp.numpy().reshape(-1, 5)
    assert len(geom_solimp) == hard.model.shape_count == 25
    np.testing.assert_allclose(geom_solimp, np.tile([0.99, 0.999, 0.001, 0.5, 2.0], (25, 1)), rtol=1e-6)
    default = worlds.solver.mjw_model.geom_solimp.numpy().reshape(-1, 5)
    np.testing.assert_allclose(default, np.tile([0.9, 0.95, 0.001, 0.5, 2.0], (len(default), 1)), rtol=1e-6)
    with pytest.raises(ValueError, match="solimp"):
        build_humanoid_worlds(1, device="cpu", contact_solimp=(0.9, 1.2, 0.001))


def test_toe_gain_scale_scales_the_toe_drives_alone_down_to_the_solver(worlds):
    from morph_warp.sim.humanoid import TOE_BODIES, build_humanoid_worlds

    soft = build_humanoid_worlds(1, device="cpu", gains="phc", toe_gain_scale=0.2)
    toe_dofs = np.concatenate([np.arange(6 + 3 * (NAMES.index(n) - 1), 6 + 3 * NAMES.index(n)) for n in TOE_BODIES])
    ke, ke0 = soft.model.joint_target_ke.numpy()[:75], worlds.model.joint_target_ke.numpy()[:75]
    kd, kd0 = soft.model.joint_target_kd.numpy()[:75], worlds.model.joint_target_kd.numpy()[:75]
    np.testing.assert_allclose(ke[toe_dofs], 0.2 * ke0[toe_dofs], rtol=1e-6)
    np.testing.assert_allclose(kd[toe_dofs], 0.2 * kd0[toe_dofs], rtol=1e-6)
    assert ke0[toe_dofs].min() == 500.0  # PHC's toe
    others = np.setdiff1d(np.arange(75), toe_dofs)
    np.testing.assert_array_equal(ke[others], ke0[others])
    np.testing.assert_array_equal(kd[others], kd0[others])
    # and MuJoCo's position actuators carry them: gain kp, bias -kp q - kd qd
    gain = soft.solver.mjw_model.actuator_gainprm.numpy().reshape(-1, 10)[:, 0]
    assert np.isclose(gain, 100.0).sum() == len(toe_dofs)  # no other PHC drive is at 100
    with pytest.raises(ValueError, match="toe_gain_scale"):
        build_humanoid_worlds(1, device="cpu", toe_gain_scale=0.0)


def test_the_mass_matrix_is_factorised_densely_and_the_physics_is_that_of_the_sparse_path(worlds, newton_mods):
    """By default the humanoid's 75-DoF block of the mass matrix is factorised by one tile Cholesky a world of
    DENSE_FACTOR_BLOCK_DIM threads, not by MuJoCo Warp's sparse LDL (one launch per tree level, its choice above 64
    DoFs); MuJoCo Warp's limit is put back after the build; and falling, driven worlds end 120 solver steps within
    float rounding of the sparse path's."""
    from mujoco_warp._src import types as mjw_types

    from morph_warp.sim.humanoid import DENSE_FACTOR_BLOCK_DIM, build_humanoid_worlds

    _, newton = newton_mods
    limit = mjw_types.M_BLOCK_DENSE_MAX
    sparse = build_humanoid_worlds(WORLDS, device="cpu", gains="phc", dense_mass_factor=False)
    assert mjw_types.M_BLOCK_DENSE_MAX == limit == 64
    dense_model, sparse_model = worlds.solver.mjw_model, sparse.solver.mjw_model
    dims = dense_model.block_dim
    assert dims.cholesky_factorize == dims.cholesky_factorize_solve == DENSE_FACTOR_BLOCK_DIM
    assert sparse_model.block_dim.cholesky_factorize_solve == mjw_types.BlockDim().cholesky_factorize_solve
    assert [(t.size, t.adr.size) for t in dense_model.M_tiles] == [(75, 1)] and len(dense_model.qLD_updates) == 0
    assert sparse_model.M_tiles == () and len(sparse_model.qLD_updates) > 10
    q, ends = _dropped_and_driven((worlds, sparse), newton, seed=5)
    start = _fresh_state(worlds, newton, q).body_q.numpy()
    assert np.abs(ends[0][:, :3] - start[:, :3]).max() > 0.01  # the bodies moved
    np.testing.assert_allclose(ends[0], ends[1], atol=1e-4)


def test_on_cuda_the_dense_factorisation_simulates_as_the_sparse_one(newton_mods):
    """The dense tile Cholesky at DENSE_FACTOR_BLOCK_DIM threads, as training and refine run it on a GPU: falling,
    driven worlds end 120 solver steps as MuJoCo Warp's sparse LDL ends them, within float rounding."""
    wp, newton = newton_mods
    if not wp.is_cuda_available():
        pytest.skip("needs CUDA")
    from morph_warp.sim.humanoid import build_humanoid_worlds

    dense, sparse = (build_humanoid_worlds(WORLDS, device="cuda", gains="phc", dense_mass_factor=d) for d in (True, False))
    q, ends = _dropped_and_driven((dense, sparse), newton, seed=5)
    start = _fresh_state(sparse, newton, q).body_q.numpy()
    assert np.abs(ends[1][:, :3] - start[:, :3]).max() > 0.01
    np.testing.assert_allclose(ends[0], ends[1], atol=1e-3)
