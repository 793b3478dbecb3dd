"""The physiological passive model (the default): calibration kept, one rest pose everywhere,
no clench, tenodesis, the same law in the statics and in MuJoCo."""

import math

import mujoco
import numpy as np
import pytest

from relaxed_hand_addon import core
from relaxed_hand_addon.core.forearm import gravity_vector, gravity_vectors
from relaxed_hand_addon.core.hand import mjcf, paper_data
from relaxed_hand_addon.core.hand.dofs import DOF_INDEX, calibration_of, default_deviations, default_rest_angles
from relaxed_hand_addon.core.physics import dynamics, passive
from relaxed_hand_addon.core.physics.statics import equilibrium
from relaxed_hand_addon.core.rotations import matrix_to_quat

MCP = [DOF_INDEX[f"{f}_mcp_flexion"] for f in core.FINGERS]
PIP = [DOF_INDEX[f"{f}_pip_flexion"] for f in core.FINGERS]
DIP = [DOF_INDEX[f"{f}_dip_flexion"] for f in core.FINGERS]
G = paper_data.GRAVITY_M_S2


def observed_angles():
    qd, dev = default_rest_angles(), default_deviations()
    return {n: qd[i] + dev[i] for i, n in enumerate(core.DOF_NAMES) if dev[i] is not None}


@pytest.mark.parametrize("fixture", ["physio_right", "physio_left"])
def test_free_steady_state_reproduces_every_table2_angle(fixture, request):
    hand = request.getfixturevalue(fixture)
    assert hand.passive == "physiological" and hand.tenodesis
    for name, obs in observed_angles().items():
        inc, rot = (math.radians(x) for x in paper_data.CALIBRATION_ORIENTATIONS_DEG[calibration_of(name)])
        q = core.steady_state(hand, inc, -rot if hand.side == "left" else rot)
        assert abs(math.degrees(q[DOF_INDEX[name]] - obs)) < 0.25, name
    assert hand.report["max_calibration_residual_deg"] < 0.25


def test_stiffness_is_the_measured_one_where_measured(physio_right):
    k = dict(zip(core.DOF_NAMES, physio_right.stiffness))
    # The default hand is the reference adult hand: [Tsa23] as printed.
    for f, (mcp, pip, dip, abd) in paper_data.TSAKONAS2023_STIFFNESS.items():
        assert k[f"{f}_mcp_flexion"] == pytest.approx(mcp, rel=1e-9)
        assert k[f"{f}_pip_flexion"] == pytest.approx(pip, rel=1e-9)
        assert k[f"{f}_dip_flexion"] == pytest.approx(dip, rel=1e-9)
        assert k[f"{f}_mcp_abduction"] == pytest.approx(abd, rel=1e-9)
    # The wrist's fitted flexion stiffness is Formica's measured one within 10 %.
    assert k["wrist_flexion"] == pytest.approx(paper_data.FORMICA2012_WRIST_STIFFNESS["flexion"], rel=0.1)


def test_report_lists_the_law_per_joint(physio_right):
    law = physio_right.report["passive_law"]
    assert set(law) == set(core.DOF_NAMES)
    index_mcp = law["index_mcp_flexion"]
    assert "double exponential" in index_mcp["law"] and "[Tsa23]" in index_mcp["stiffness_source"]
    assert index_mcp["end_ratio_low"] == pytest.approx(21.8, abs=0.2)
    assert index_mcp["end_ratio_high"] == pytest.approx(19.5, abs=0.2)
    assert index_mcp["tenodesis_slope"] == 0.30 and index_mcp["tenodesis_source"].startswith("[Su05]")
    assert index_mcp["tenodesis_coupling"] > 0.30  # gravity stiffens the horizontal finger
    assert "fitted" in law["wrist_flexion"]["stiffness_source"]
    assert physio_right.report["passive_model"] == "physiological"


def test_law_stiffens_toward_both_range_ends(physio_right):
    springs = physio_right.springs
    r = np.asarray(physio_right.set_points)
    lo, hi = np.asarray(physio_right.ranges).T
    for i in MCP + PIP + DIP:
        near = r.copy()
        near[i] += 1e-6
        at_rest = springs.block_stiffness(near[None])[0, i]
        q_lo, q_hi = r.copy(), r.copy()
        q_lo[i], q_hi[i] = lo[i] - 1e-6, hi[i] + 1e-6
        # The tenodesis spring's length includes the wrist (0 here): ends in theta.
        ratio_lo = springs.block_stiffness(q_lo[None])[0, i] / at_rest
        ratio_hi = springs.block_stiffness(q_hi[None])[0, i] / at_rest
        assert at_rest == pytest.approx(physio_right.stiffness[i], rel=1e-12)
        assert ratio_lo == pytest.approx(physio_right.end_ratios[i][0], rel=0.02)
        assert ratio_hi == pytest.approx(physio_right.end_ratios[i][1], rel=0.02)


def _law_errors(hand, law):
    """Per DOF and side, the largest gap between the realised moment and the double exponential's
    over that side of the range, over the exact moment at the range end."""
    r = np.asarray(hand.set_points)
    rng = np.asarray(hand.ranges)
    a, b = passive.exponents(r, rng, hand.end_ratios)
    out = []
    for side, end in ((0, rng[:, 0]), (1, rng[:, 1])):
        t = np.linspace(0.0, 1.0, 201)[:, None]
        x = t * (end - r)
        exact = passive.double_exponential(x, 1.0, a, b)
        real = np.array([passive.unit_moment(xx, r, rng, hand.end_ratios, law=law) for xx in x])
        out.append(np.max(np.abs(real - exact), axis=0) / np.abs(exact[-1]))
    return np.array(out)


def test_springs_follow_the_double_exponential(physio_right):
    """The cubic springs follow the law within 8 % of its moment at the range end over each
    side of every joint's range (the staircase before them missed it by up to about half)."""
    cubic, stairs = _law_errors(physio_right, "cubic"), _law_errors(physio_right, "staircase")
    assert cubic.max() < 0.08
    assert stairs.max() > 0.3
    # one linear spring and one cubic per side: 58 tendon springs in all, no actuator
    model = physio_right.compiled("free")
    assert model.nu == 6 and model.ntendon == 58 and np.any(model.tendon_stiffnesspoly)


def test_the_tunings_unit_moment_is_the_springs_moment(physio_right):
    """The closed form the tuning solves with is the moment of the springs MuJoCo applies,
    across both sides of every range and past its ends."""
    r = np.asarray(physio_right.set_points)
    rng = np.asarray(physio_right.ranges)
    zeros = np.zeros(len(r))
    for law in passive.LAWS:
        springs = passive.build_springs(r, np.ones(len(r)), rng, physio_right.end_ratios, zeros,
                                        zeros.astype(int), law=law)
        for t in np.linspace(-1.2, 1.2, 61):
            x = np.where(t > 0, t * (rng[:, 1] - r), -t * (r - rng[:, 0]))
            expected = springs.torques((r + x)[None])[0]
            got = passive.unit_moment(x, r, rng, physio_right.end_ratios, law=law)
            assert np.allclose(got, expected, rtol=1e-12, atol=1e-14)
            assert np.all(got * x <= 0.0)  # a restoring moment


def test_hands_stored_with_the_staircase_springs_keep_them():
    """A physiological model stored before the cubic springs (its record has no spring law)
    keeps the springs it was sampled with: its lookup is its own statics' relaxed pose."""
    import pathlib

    path = pathlib.Path(__file__).resolve().parents[1] / "samples" / "physiological_staircase_right_format3.rhand"
    old = core.load_model(str(path))
    hand = old.hand
    assert hand.passive == "physiological" and hand.spring_law == "staircase"
    assert hand.springs.coefficients.shape == (23, 1 + 2 * passive.KNOTS_PER_SIDE, 3)
    inc, rot = np.radians([10.0, -40.0, 60.0]), np.radians([0.0, 120.0, -150.0])
    assert np.degrees(np.abs(old.lookup_many(inc, rot) - core.steady_states(hand, inc, rot))).max() < 0.5
    model = mjcf.compile_model(hand.mjcf("fixed"))
    data = mujoco.MjData(model)
    q = np.asarray(hand.set_points) + 0.2
    data.qpos[mjcf.dof_qpos_addresses(model)] = q
    mujoco.mj_forward(model, data)
    assert np.allclose(hand.springs.torques(q[None])[0], data.qfrc_spring[mjcf.dof_qvel_addresses(model)],
                       rtol=1e-9, atol=1e-12)
    record = hand.to_dict()
    assert record["spring_law"] == "staircase"
    assert core.TunedHand.from_dict(record).springs.coefficients.shape[1] == 7


def test_passive_torques_of_statics_equal_mujocos(physio_right):
    """The twin of test_batched_statics_match_mujoco for the passive law: the statics'
    springs and MuJoCo's joint and tendon springs give the same joint torques."""
    model = mjcf.compile_model(physio_right.mjcf("fixed"))
    data = mujoco.MjData(model)
    qadr, vadr = mjcf.dof_qpos_addresses(model), mjcf.dof_qvel_addresses(model)
    lo, hi = np.asarray(physio_right.ranges).T
    rng = np.random.default_rng(1)
    springs = physio_right.springs
    for _ in range(20):
        q = rng.uniform(lo - 0.05, hi + 0.05)
        data.qpos[qadr] = q
        data.qvel[:] = 0
        mujoco.mj_forward(model, data)
        passive = data.qfrc_spring[vadr]
        assert model.nu == 0 and not np.any(data.qfrc_actuator)
        assert np.allclose(springs.torques(q[None])[0], passive, rtol=1e-9, atol=1e-12)
        # and the energy the statics minimise has the springs' torques as its gradient
        h = 1e-7
        for k in (DOF_INDEX["wrist_flexion"], DOF_INDEX["index_pip_flexion"]):
            e = np.eye(23)[k] * h
            fd = (springs.energy((q + e)[None]) - springs.energy((q - e)[None]))[0] / (2 * h)
            assert fd == pytest.approx(-passive[k], abs=1e-7)


def _sphere(step_deg):
    incs = np.radians(np.arange(-90.0, 90.0 + 1e-9, step_deg))
    rots = np.radians(np.arange(-180.0, 180.0, step_deg))
    I, R = np.meshgrid(incs, rots, indexing="ij")
    return I.ravel(), R.ravel()


def _palm_up_band():
    """The former bistable band, densely: forearm raised 0-85 degrees, palm within 75 of up."""
    incs = np.radians(np.arange(0.0, 86.0, 3.0))
    rots = np.radians(np.concatenate([np.arange(105.0, 180.0, 3.0), np.arange(-180.0, -104.0, 3.0)]))
    I, R = np.meshgrid(incs, rots, indexing="ij")
    return I.ravel(), R.ravel()


def test_one_rest_pose_at_every_orientation(physio_right):
    """From four very different starts (the set points, a loose fist, fingers and wrist
    on their extension limits, mid-range) the statics land on one pose everywhere."""
    hand = physio_right
    i1, r1 = _sphere(15.0)
    i2, r2 = _palm_up_band()
    inc, rot = np.concatenate([i1, i2]), np.concatenate([r1, r2])
    grav = gravity_vectors(inc, rot) * G
    lo, hi = np.asarray(hand.ranges).T
    r = np.asarray(hand.set_points)
    starts = [r, lo + 0.8 * (hi - lo), lo + 0.02, 0.5 * (lo + hi)]
    args, kwargs = hand.statics_args()
    poses = []
    for s in starts:
        q, ok, _ = equilibrium(hand.tree, grav, *args, q0=np.broadcast_to(s, (len(inc), 23)), max_iterations=300,
                               **kwargs)
        assert ok.all()
        poses.append(q)
    spread = np.max([np.max(np.abs(q - poses[0]), axis=1) for q in poses[1:]], axis=0)
    assert np.degrees(spread.max()) < 0.01, (np.degrees(inc[spread.argmax()]), np.degrees(rot[spread.argmax()]))
    # and that pose is the steady state the lookup is built from
    ss = core.steady_states(hand, inc, rot)
    assert np.degrees(np.max(np.abs(ss - poses[0]))) < 0.01


def test_no_clench_and_no_hyperextension_over_the_sphere(physio_model):
    """Every grid node (2 degrees over the whole sphere, the palm-up band included)."""
    Q = np.degrees(physio_model.angles.reshape(-1, 23))
    assert Q[:, PIP].min() >= 0.0 and Q[:, DIP].min() >= -5.0 and Q[:, MCP].min() >= -15.0
    assert Q[:, MCP].max() <= 75.0 and Q[:, PIP].max() <= 90.0


def test_continuous_through_the_former_bistable_band(physio_right):
    rots = np.radians(np.arange(110.0, 251.0, 10.0))
    incs = np.radians(np.arange(0.0, 86.0, 1.0))
    I, R = np.meshgrid(incs, rots, indexing="ij")
    q = core.steady_states(physio_right, I.ravel(), R.ravel()).reshape(len(incs), len(rots), 23)
    step = np.degrees(np.max(np.abs(np.diff(q, axis=0)), axis=(0, 2)))
    assert step.max() < 3.0


def _path(keys, fps=60):
    """Times, wrist positions and quaternions of an arm path through (t, inclination, rotation) keys."""
    kt, ki, kr = (np.array(v, dtype=float) for v in zip(*keys))
    t = np.arange(0.0, kt[-1] + 1e-9, 1.0 / fps)
    inc, rot = np.interp(t, kt, ki), np.interp(t, kt, kr)
    R = core.forearm_rotation(inc, rot)
    return t, 0.26 * R[:, :, 0], matrix_to_quat(R)


def test_three_arm_paths_settle_to_one_pose(physio_right):
    target_i, target_r = math.radians(45.0), math.radians(170.0)
    hang = -0.5 * math.pi
    paths = {
        "raise at constant rotation": [(0, hang, target_r), (1.0, target_i, target_r), (4.0, target_i, target_r)],
        "palm up first, then raise": [(0, hang, 0.0), (0.5, -0.3, 0.0), (0.8, -0.3, target_r), (1.3, target_i, target_r),
                                      (4.3, target_i, target_r)],
        "lower from pointing up": [(0, math.radians(85.0), target_r), (1.0, target_i, target_r), (4.0, target_i, target_r)],
    }
    ends = {}
    for name, keys in paths.items():
        t, p, q = _path(keys)
        ends[name] = core.simulate(physio_right, t, p, q)[-1]
    ref = core.steady_state(physio_right, target_i, target_r)
    for name, q in ends.items():
        assert np.degrees(np.max(np.abs(q - ref))) < 1.0, name


def test_kinematic_and_dynamic_agree_once_the_arm_holds_still(physio_right, physio_model):
    t, p, q = _path([(0, -1.2, 0.3), (0.6, 0.7, 2.6), (3.6, 0.7, 2.6)])
    out = core.simulate(physio_right, t, p, q)
    assert np.degrees(np.max(np.abs(out[-1] - physio_model.lookup(0.7, 2.6)))) < 0.5


def test_tenodesis_follows_su_et_al(physio_right):
    """Palm down the wrist sags into flexion; with tenodesis the fingers open by about
    Su et al.'s slopes times that flexion (against the same hand tuned without it)."""
    plain = core.tune(core.default_hand("right"), tenodesis=False, fit_damping=False)
    assert not plain.tenodesis and not np.any(plain.coupling)
    a = core.steady_state(physio_right, 0.0, 0.0)
    b = core.steady_state(plain, 0.0, 0.0)
    psi = a[DOF_INDEX["wrist_flexion"]]
    assert math.degrees(psi) > 10.0
    for joint, idx in (("mcp", MCP), ("pip", PIP), ("dip", DIP)):
        expected = -paper_data.SU2005_TENODESIS_SLOPES[joint] * psi
        change = a[idx] - b[idx]
        assert np.all(change < 0), joint
        ratio = change / expected
        assert np.all((ratio > 1 / 1.6) & (ratio < 1.6)), (joint, ratio)


def test_simulated_rest_matches_static_equilibrium(physio_right):
    for inc, rot in [(-1.2, 0.4), (0.6, 2.9), (0.0, -1.57)]:
        sim = dynamics.HandSim(physio_right)
        sim.set_gravity(gravity_vector(inc, rot) * G)
        q_static = core.steady_state(physio_right, inc, rot)
        sim.set_state(q_static + 0.05)
        _, q = sim.run_released(4.0)
        assert np.degrees(np.max(np.abs(q[-1] - q_static))) < 0.1


def test_relaxation_times_still_match_table_1(physio_right):
    times = physio_right.report["relaxation_time_simulated_s"]
    for key, (target, _) in paper_data.TABLE1_RELAXATION_S.items():
        assert times[key] == pytest.approx(target, abs=0.02)


def test_default_sampler_has_no_fold_tracking(physio_right, monkeypatch):
    from relaxed_hand_addon.core.folds import branches, fold_columns

    def forbidden(*a, **k):
        raise AssertionError("the physiological model's sampler used the fold machinery")

    monkeypatch.setattr(fold_columns, "build", forbidden)
    monkeypatch.setattr(branches, "climb", forbidden)
    km = core.sample(physio_right, rotation_step_deg=10)
    assert len(km.fine.strips) == 0 and len(km.fine.rotations) == 0
    q = core.steady_states(physio_right, [0.3, -0.5], [2.9, 1.0])
    assert np.all(np.isfinite(q))


def test_lookup_accuracy_at_1000_orientations(physio_model, physio_right):
    rng = np.random.default_rng(7)
    inc = np.arcsin(rng.uniform(-1, 1, 1000))
    rot = rng.uniform(-math.pi, math.pi, 1000)
    err = np.degrees(np.max(np.abs(physio_model.lookup_many(inc, rot) - core.steady_states(physio_right, inc, rot)),
                            axis=1))
    assert err.max() <= 0.5 and np.median(err) < 0.05


def test_model_file_round_trip_and_paper_files_still_load(physio_model, right_hand, tmp_path):
    path = str(tmp_path / "p.rhand")
    physio_model.save(path)
    back = core.load_model(path)
    assert back.hand.passive == "physiological" and back.hand.tenodesis
    assert np.allclose(back.hand.coupling, physio_model.hand.coupling)
    assert np.allclose(back.lookup(0.4, 2.8), physio_model.lookup(0.4, 2.8))
    # A model stored before the physiological model (format 2), kept in samples/ as written.
    import pathlib

    old = core.load_model(str(pathlib.Path(__file__).resolve().parents[1] / "samples" / "paper_right_format2.rhand"))
    assert old.hand.passive == "paper" and old.hand.springs is None and not old.hand.tenodesis
    assert old.fine.rotations.size > 300  # the paper's model, with its fine columns across snaps


def test_bad_passive_model_is_refused():
    with pytest.raises(core.TuningError, match="passive model"):
        core.tune(core.default_hand(), passive="linear")


def test_size_does_not_change_the_relaxed_angles():
    small = core.tune(core.default_hand("right", hand_length=0.15), fit_damping=False)
    big = core.tune(core.default_hand("right", hand_length=0.22), fit_damping=False)
    for inc, rot in [(0.4, 2.8), (-0.8, 1.0), (0.0, 0.0)]:
        a, b = core.steady_state(small, inc, rot), core.steady_state(big, inc, rot)
        assert np.degrees(np.max(np.abs(a - b))) < 3.0


def test_the_statics_are_as_accurate_at_any_size():
    """A uniformly scaled hand (the same proportions: a character's object scale) rests at the
    same angles to the solver's accuracy: its tolerance follows the hand's own torques (with a
    fixed 1e-8 N m a 2 cm hand was solved 0.008 degree off, a thousand times looser)."""
    poses = {}
    for length in (0.021, 0.189, 0.5):
        hand = core.tune(core.default_hand("right", hand_length=length), fit_damping=False)
        assert hand.tree.torque_scale > 0
        poses[length] = core.steady_states(hand, [0.3, -0.9, 1.2], [2.0, 0.4, 3.0])
    for length in (0.021, 0.5):
        assert np.degrees(np.max(np.abs(poses[length] - poses[0.189]))) < 1e-4


def test_build_equals_tune_then_sample():
    """core.build overlaps the damping fit with the sampling: the same model as one after the other."""
    hand = core.default_hand("left")
    scale = {"wrist": 2.0, "thumb": 1.0, "fingers": 1.5}
    km = core.build(hand, rotation_step_deg=10, stiffness_scale=scale)
    ref = core.sample(core.scaled_stiffness(core.tune(hand), **scale), rotation_step_deg=10)
    assert np.array_equal(km.angles, ref.angles)
    assert km.hand.damping_factors == ref.hand.damping_factors
    assert np.allclose(km.hand.damping, ref.hand.damping, rtol=1e-12)
    assert np.allclose(km.hand.stiffness, ref.hand.stiffness, rtol=1e-12)
    assert km.hand.report["stiffness_scale"] == scale and km.build_seconds > 0


def test_build_progress_can_cancel():
    class Stop(Exception):
        pass

    calls = []

    def progress(f):
        calls.append(f)
        if f > 0.5:
            raise Stop()

    with pytest.raises(Stop):
        core.build(core.default_hand(), rotation_step_deg=10, progress=progress)
    assert calls and max(calls) > 0.5


def test_a_cancelled_build_leaves_no_simulation_running():
    import threading

    class Stop(Exception):
        pass

    def progress(f):
        if f > 0.2:
            raise Stop()

    with pytest.raises(Stop):
        core.build(core.default_hand(), rotation_step_deg=10, progress=progress)
    assert not [t for t in threading.enumerate() if t.name == "relaxed_hand damping fit"]


def test_the_grids_unconfirmed_newton_steps_stay_on_the_converged_grid(physio_right):
    # The sampler ends most poses with one Newton step that no evaluation confirms
    # (physics/relaxed.GRID_STEP_LIMIT): against every pose solved to the solver's tolerance.
    from relaxed_hand_addon.core.lookup.grid import grid_axes
    from relaxed_hand_addon.core.physics import relaxed

    inc, rot = grid_axes(2.0)
    rot = rot[::15]  # 12 columns: every row, a fraction of the work
    exact, ok_exact = relaxed.climb_rows(physio_right, inc, rot, step_limit=None)
    quick, ok_quick = relaxed.climb_rows(physio_right, inc, rot)
    assert ok_exact and ok_quick
    assert np.degrees(np.max(np.abs(quick - exact))) < 0.005
    assert not np.array_equal(quick, exact)  # the shortcut was taken


def test_newton_polish_takes_only_small_safe_steps(physio_right):
    from relaxed_hand_addon.core.physics.statics import newton_polish

    args, kwargs = physio_right.statics_args()
    # Orientations where no joint rests on a limit (a pose nudged off one is refused: its
    # Newton step would cross the limit, which takes a line search).
    Gs = gravity_vectors(np.array([-0.4, 0.5, 0.9]), np.array([0.3, 2.5, 1.4])) * G
    q_eq, ok, _ = equilibrium(physio_right.tree, Gs, *args, **kwargs)
    lo, hi = np.asarray(physio_right.ranges).T
    assert ok.all() and np.all((q_eq > lo + 1e-3) & (q_eq < hi - 1e-3))
    near = q_eq + 2e-4
    far = q_eq + 0.01  # above the limit, within ten times it
    q, accepted, starts = newton_polish(physio_right.tree, np.vstack([Gs, Gs]), *args,
                                        q0=np.vstack([near, far]), step_limit=3e-3, **kwargs)
    assert accepted.tolist() == [True] * 3 + [False] * 3
    assert np.degrees(np.max(np.abs(q[:3] - q_eq))) < 1e-4  # quadratic: (2e-4 rad)^2
    assert np.array_equal(q[3:], far)  # not accepted: given back as it was
    # ...and its suggested start is the Newton step's end, nearer than where it began.
    assert np.all(np.max(np.abs(starts[3:] - q_eq), axis=1) < np.max(np.abs(far - q_eq), axis=1))


def test_anderson_mixing_reaches_the_plain_iterations_constants_in_fewer_rounds(monkeypatch):
    from relaxed_hand_addon.core.tuning import anderson, physiological

    geometry = core.default_hand("right")
    mixed = core.tune(geometry)
    monkeypatch.setattr(physiological, "Anderson", lambda: anderson.Anderson(depth=0))  # depth 0: plain rounds
    plain = core.tune(geometry)
    assert mixed.report["stiffness_iterations"] <= plain.report["stiffness_iterations"] // 2
    assert np.max(np.abs(mixed.springs.coupling - plain.springs.coupling)) < 1e-6
    assert np.max(np.abs(mixed.springs.lower - plain.springs.lower)) < 1e-6
    scale = np.abs(plain.springs.coefficients).max()
    assert np.max(np.abs(mixed.springs.coefficients - plain.springs.coefficients)) < 1e-6 * scale


def test_anderson_solves_a_linear_contraction_fast():
    from relaxed_hand_addon.core.tuning.anderson import Anderson

    rng = np.random.default_rng(3)
    A = rng.normal(size=(6, 6))
    A *= 0.9 / np.max(np.abs(np.linalg.eigvals(A)))
    b = rng.normal(size=6)
    fixed = np.linalg.solve(np.eye(6) - A, b)

    def rounds(mixer):
        x = np.zeros(6)
        for n in range(1, 500):
            fx = A @ x + b
            if np.max(np.abs(fx - x)) < 1e-10:
                return n, fx
            x = mixer.next(x, fx)
        raise AssertionError("did not converge")

    n_plain, x_plain = rounds(Anderson(depth=0))
    n_mixed, x_mixed = rounds(Anderson(depth=6))
    assert np.allclose(x_plain, fixed, atol=1e-8) and np.allclose(x_mixed, fixed, atol=1e-8)
    assert n_mixed <= 10 < n_plain
