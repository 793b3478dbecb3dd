"""The 23-DOF MuJoCo hand: DOF table, signs, geometry, masses, statics against MuJoCo."""

import math

import mujoco
import numpy as np
import pytest

from relaxed_hand_addon import core
from relaxed_hand_addon.core.physics import dynamics
from relaxed_hand_addon.core.hand import mjcf, paper_data
from relaxed_hand_addon.core.forearm import gravity_vector
from relaxed_hand_addon.core.physics.tree import Tree

EXPECTED_NAMES = [
    "wrist_flexion", "wrist_deviation", "thumb_cmc_abduction", "thumb_cmc_flexion", "thumb_cmc_rotation",
    "thumb_mcp_flexion", "thumb_ip_flexion",
] + [f"{f}_{d}" for f in ("index", "middle", "ring", "little")
     for d in ("mcp_flexion", "mcp_abduction", "pip_flexion", "dip_flexion")]


def compiled(hand_geometry, forearm="fixed"):
    ks = np.full(23, 0.05)
    xml = mjcf.build_mjcf(hand_geometry, core.hand.dofs.default_rest_angles(), ks, ks * 0.2, forearm=forearm)
    return mjcf.compile_model(xml)


def test_dof_names_order():
    assert list(core.DOF_NAMES) == EXPECTED_NAMES
    assert core.N_DOF == 23


def site_after(model, data, name, dof, angle):
    data.qpos[:] = 0
    data.qpos[model.joint(dof).qposadr] = angle
    mujoco.mj_kinematics(model, data)
    return data.site(name).xpos.copy()


@pytest.mark.parametrize("side", ["right", "left"])
def test_sign_conventions(side):
    g = core.default_hand(side)
    m = compiled(g)
    d = mujoco.MjData(m)
    thumb_y = 1.0 if side == "right" else -1.0
    for f in ("index", "little"):
        tip0 = site_after(m, d, f"{f}_tip", f"{f}_mcp_flexion", 0.0)
        assert site_after(m, d, f"{f}_tip", f"{f}_mcp_flexion", 0.3)[2] < tip0[2] - 0.01  # toward the palm
        assert site_after(m, d, f"{f}_tip", f"{f}_pip_flexion", 0.3)[2] < tip0[2] - 0.005
        # abduction positive toward the thumb
        assert (site_after(m, d, f"{f}_tip", f"{f}_mcp_abduction", 0.2)[1] - tip0[1]) * thumb_y > 0.005
    tip0 = site_after(m, d, "middle_tip", "wrist_flexion", 0.0)
    assert site_after(m, d, "middle_tip", "wrist_flexion", 0.3)[2] < tip0[2] - 0.03  # palmar
    # ulnar deviation = toward the little finger = away from the thumb
    assert (site_after(m, d, "middle_tip", "wrist_deviation", 0.3)[1] - tip0[1]) * thumb_y < -0.03
    # thumb: CMC abduction away from the index, CMC flexion toward the palm
    t0 = site_after(m, d, "thumb_tip", "thumb_cmc_abduction", 0.0)
    assert (site_after(m, d, "thumb_tip", "thumb_cmc_abduction", 0.3)[1] - t0[1]) * thumb_y > 0.01
    assert site_after(m, d, "thumb_tip", "thumb_cmc_flexion", 0.3)[2] < t0[2] - 0.01


def test_default_hand_proportions_and_mass():
    g = core.default_hand("right")
    m = compiled(g)
    mass = mjcf.hand_mass(m)
    target = paper_data.HAND_MASS_FRACTION * paper_data.REFERENCE_BODY_MASS_KG
    assert abs(mass - target) / target < 0.15, mass
    # hand length: wrist to middle fingertip ~ the requested length
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    assert d.site("middle_tip").xpos[0] == pytest.approx(paper_data.DEFAULT_HAND_LENGTH_M, rel=0.02)


def test_left_hand_mirrors_right():
    r, l = core.default_hand("right"), core.default_hand("left")
    mr, ml = compiled(r), compiled(l)
    dr, dl = mujoco.MjData(mr), mujoco.MjData(ml)
    q = np.radians(np.random.default_rng(3).uniform(-20, 40, mr.nq))
    dr.qpos[:] = q
    dl.qpos[:] = q
    mujoco.mj_kinematics(mr, dr)
    mujoco.mj_kinematics(ml, dl)
    for site in ("thumb_tip", "index_tip", "little_tip"):
        a, b = dr.site(site).xpos, dl.site(site).xpos
        assert np.allclose(a * [1, -1, 1], b, atol=1e-9)


def test_batched_statics_match_mujoco():
    g = core.default_hand("right")
    m = compiled(g)
    d = mujoco.MjData(m)
    tree = Tree.from_model(m)
    qadr, vadr = mjcf.dof_qpos_addresses(m), mjcf.dof_qvel_addresses(m)
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = rng.uniform(-0.5, 1.2, 23)
        G = gravity_vector(rng.uniform(-1.5, 1.5), rng.uniform(-3, 3)) * 9.81
        m.opt.gravity[:] = G
        d.qpos[qadr] = q
        d.qvel[:] = 0
        mujoco.mj_forward(m, d)
        tau, J, _ = tree.statics(q[None], G)
        assert np.allclose(tau[0], -d.qfrc_bias[vadr], atol=1e-12)
        eps = 1e-6
        fd = np.array([(tree.gravity_torques((q + eps * e)[None], G) - tree.gravity_torques((q - eps * e)[None], G))[0]
                       for e in np.eye(23)]).T / (2 * eps)
        assert np.allclose(J[0], fd, atol=1e-8)


@pytest.mark.parametrize("side,scale", [("right", 1.0), ("left", 1.0), ("right", 0.6), ("left", 1.3)])
def test_tree_from_the_layout_is_the_compiled_models_tree(side, scale):
    # The tree a kinematic bake uses without compiling MuJoCo is the compiled model's to rounding.
    from relaxed_hand_addon.core.hand.geometry import scaled

    g = scaled(core.default_hand(side), scale)
    compiled_tree = Tree.from_model(compiled(g))
    tree = Tree.from_layout(g)
    assert tree.body_names == compiled_tree.body_names and tree.body_joints == compiled_tree.body_joints
    for name in ("parent", "ancestor", "subtree"):
        assert np.array_equal(getattr(tree, name), getattr(compiled_tree, name)), name
    for name in ("body_R0", "body_p0", "body_com", "joint_axis"):
        assert np.allclose(getattr(tree, name), getattr(compiled_tree, name), rtol=0, atol=1e-15), name
    assert np.allclose(tree.body_mass, compiled_tree.body_mass, rtol=1e-14, atol=0)
    assert compiled_tree.body_mass.sum() > 0.1 * scale ** 3  # the masses are there, not zeros on both sides


@pytest.mark.parametrize("key", list(paper_data.CALIBRATION_ORIENTATIONS_DEG))
def test_model_steps_one_second_without_warnings(right_hand, key):
    inc, rot = (math.radians(x) for x in paper_data.CALIBRATION_ORIENTATIONS_DEG[key])
    sim = dynamics.HandSim(right_hand)
    sim.set_gravity(gravity_vector(inc, rot) * 9.81)
    sim.set_state(np.asarray(right_hand.set_points))
    t, q = sim.run_released(1.0)
    assert t[-1] == pytest.approx(1.0)
    assert all(int(sim.data.warning[i].number) == 0 for i in range(len(sim.data.warning)))
    assert np.all(np.isfinite(q))


def test_simulated_rest_matches_static_equilibrium(right_hand):
    # MuJoCo, left to settle, lands on the statics solver's pose.
    for inc, rot in [(-1.2, 0.4), (0.3, 2.0), (0.0, -1.57)]:
        sim = dynamics.HandSim(right_hand)
        sim.set_gravity(gravity_vector(inc, rot) * 9.81)
        q_static = core.steady_state(right_hand, inc, rot)
        sim.set_state(q_static + 0.05)
        _, q = sim.run_released(4.0)
        assert np.degrees(np.max(np.abs(q[-1] - q_static))) < 0.1


def test_limit_overshoot_under_gravity_is_below_a_tenth_of_a_degree(right_hand):
    # Palm up, forearm raised 40 degrees: the index DIP rests on its -10 degree limit.
    inc, rot = math.radians(40), math.pi
    q_static = core.steady_state(right_hand, inc, rot)
    pip = core.DOF_NAMES.index("index_dip_flexion")
    lo = right_hand.ranges[pip][0]
    assert q_static[pip] == pytest.approx(lo, abs=1e-9)
    sim = dynamics.HandSim(right_hand)
    sim.set_gravity(gravity_vector(inc, rot) * 9.81)
    sim.set_state(q_static)
    _, q = sim.run_released(2.0)
    overshoot = np.degrees(lo - q[-500:, pip].min())
    assert 0 <= overshoot < 0.1, overshoot


def test_geometry_errors_are_sentences():
    g = core.default_hand("right")
    bad = core.hand.geometry.scaled(g, 100.0)  # a rig in centimetres passed as metres
    with pytest.raises(core.GeometryError, match="metres"):
        core.hand.geometry.validate(bad)
    with pytest.raises(core.GeometryError, match="side"):
        core.default_hand("middle")
    d = g.to_dict()
    d["fingers"]["index"]["lengths"] = [0.0, 0.02, 0.02]
    with pytest.raises(core.GeometryError, match="zero-length"):
        core.HandGeometry.from_dict(d)
