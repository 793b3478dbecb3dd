"""Kinematic model (paper 4): orientation, samplers, lookup accuracy, storage."""

import math
import zipfile

import numpy as np
import pytest

from relaxed_hand_addon import core
from relaxed_hand_addon.core.lookup import kinematic_model, sampling
from relaxed_hand_addon.core.rotations import axis_angle_matrix


def random_rotations(n, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        a = rng.normal(size=3)
        out.append(axis_angle_matrix(a / np.linalg.norm(a), rng.uniform(0, math.pi)))
    return np.array(out)


def sphere_points(n, seed):
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1)[:, None]
    return np.arcsin(v[:, 2]), np.arctan2(v[:, 1], v[:, 0])


# --- orientation -------------------------------------------------------------


def test_orientation_encodes_gravity_in_the_forearm_frame():
    for R in random_rotations(200):
        inc, rot = core.orientation(R)
        assert -math.pi / 2 <= inc <= math.pi / 2 and -math.pi <= rot <= math.pi
        g_forearm = R.T @ np.array([0.0, 0.0, -1.0])
        assert np.allclose(core.gravity_vector(inc, rot), g_forearm, atol=1e-12)


def test_orientation_conventions():
    # Horizontal forearm, palm down: (0, 0).  Thumb up (right hand): +90.  Palm up: 180.
    assert np.allclose(core.orientation(core.forearm_rotation(0.0, 0.0)), (0.0, 0.0))
    R = core.forearm_rotation(0.0, math.pi / 2)
    assert R[2, 1] == pytest.approx(1.0)  # lateral (toward the right thumb) points up
    assert core.orientation(R)[1] == pytest.approx(math.pi / 2)
    R = core.forearm_rotation(0.0, math.pi)
    assert R[2, 2] == pytest.approx(-1.0)  # dorsal down: palm up
    inc, rot = core.orientation(core.forearm_rotation(-math.pi / 2, 0.0))
    assert inc == pytest.approx(-math.pi / 2)  # hanging


def test_orientation_ignores_heading_and_inverts_forearm_rotation():
    rng = np.random.default_rng(2)
    for _ in range(100):
        inc, rot, heading = rng.uniform(-1.5, 1.5), rng.uniform(-3.1, 3.1), rng.uniform(-3.1, 3.1)
        R = core.forearm_rotation(inc, rot, heading)
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-12) and np.linalg.det(R) == pytest.approx(1.0)
        assert np.allclose(core.orientation(R), (inc, rot), atol=1e-9)


def test_orientation_is_finite_at_the_poles():
    for pole in (-math.pi / 2, math.pi / 2):
        for rot in np.linspace(-3, 3, 7):
            inc, r = core.orientation(core.forearm_rotation(pole, rot))
            assert math.isfinite(inc) and math.isfinite(r)
            assert inc == pytest.approx(pole, abs=1e-7)


def test_orientation_vectorised():
    Rs = random_rotations(20, seed=4)
    inc, rot = core.orientation(Rs)
    assert inc.shape == (20,) and np.allclose(inc, [core.orientation(R)[0] for R in Rs])


# --- the static sampler and lookup ----------------------------------------------


def test_static_sampler_accuracy_at_1000_orientations(right_model, right_hand):
    inc, rot = sphere_points(1000, seed=0)
    ref = core.steady_states(right_hand, inc, rot)
    err = np.degrees(np.abs(right_model.lookup_many(inc, rot) - ref))
    assert np.median(err) <= 0.2
    assert err.max() <= 1.0, err.max()


def _fold_points(km, n=40, seed=5):
    """Queries just below and just above paired folds, midway between two fine columns."""
    fine = km.fine
    rng = np.random.default_rng(seed)
    pairs = [(g, e) for _, _, _, first, count in fine.strips for g in range(first, first + count - 1)
             if km._fine["paired"][g] for e in range(fine.folds.shape[1]) if fine.folds[g, e] < 5]
    pick = [pairs[k] for k in rng.choice(len(pairs), size=min(n, len(pairs)), replace=False)]
    inc, rot = [], []
    for g, e in pick:
        f = 0.5 * (fine.folds[g, e] + fine.folds[g + 1, e])
        r = 0.5 * (fine.rotations[g] + fine.rotations[g + 1])
        for d in (-0.1, 0.1):
            inc.append(f + math.radians(d))
            rot.append(math.remainder(r, 2 * math.pi))
    return np.array(inc), np.array(rot)


def test_lookup_keeps_each_side_of_a_snap(right_model, right_hand):
    # The tuned hand is bistable palm-up: the steady state snaps where a branch
    # ends.  A tenth of a degree either side of a fold, the lookup follows the
    # side the query is on instead of averaging the two.  Where the fingers'
    # folds cross between two fine columns a few such points are still read
    # on the wrong side (counted: at most 1 in 20 of these worst-case points).
    assert len(right_model.fine.strips) > 10
    inc, rot = _fold_points(right_model)
    ref = core.steady_states(right_hand, inc, rot)
    got = right_model.lookup_many(inc, rot)
    jumps = np.degrees(np.abs(ref[1::2] - ref[0::2])).max(axis=1)
    assert np.median(jumps) > 10.0  # these really are snaps
    err = np.degrees(np.abs(got - ref)).max(axis=1)
    assert np.mean(err <= 1.0) >= 0.95, np.sort(err)[-10:]
    assert np.median(err) < 0.1


def test_scalar_lookup_in_fine_strips_matches_the_vectorised_one(right_model):
    inc, rot = _fold_points(right_model, n=60, seed=2)
    one = np.array([right_model.lookup(i, r) for i, r in zip(inc, rot)])
    assert np.abs(one - right_model.lookup_many(inc, rot)).max() < 1e-12


def test_steady_state_snaps_where_its_branch_ends(right_model, right_hand):
    # A fine column's fold is where the climbing branch really ends: the
    # steady state just below keeps the fallen-back finger, just above it
    # has snapped, at that column's own rotation.
    fine = right_model.fine
    g = np.nonzero(np.sum(fine.folds < 5, axis=1) > 0)[0][0]
    f = fine.folds[g, 0]
    r = math.remainder(fine.rotations[g], 2 * math.pi)
    below, above = core.steady_states(right_hand, [f - 3e-4, f + 3e-4], [r, r])
    assert np.degrees(np.abs(above - below)).max() > 5.0
    assert np.degrees(np.abs(right_model.lookup(f - 3e-4, r) - below)).max() < 0.5
    assert np.degrees(np.abs(right_model.lookup(f + 3e-4, r) - above)).max() < 0.5


def test_steady_state_follows_a_slow_sweep_through_the_bistable_strips(right_model, right_hand):
    # The steady state's 2-degree continuation (secant predictions, folds
    # bisected) lands on the branch a sweep in 0.1-degree steps from hanging,
    # each started from the last pose, stays on: at random orientations inside
    # the fine strips, where the hand is bistable.
    from relaxed_hand_addon.core.folds.branches import Solver

    strips = right_model.fine.strips
    step = math.radians(right_model.step_deg)
    rng = np.random.default_rng(11)
    s = rng.integers(0, len(strips), 48)
    c, k0, k1 = strips[s, 0], strips[s, 1], strips[s, 2]
    rot = -math.pi + step * (c + rng.random(len(s)))
    inc = -0.5 * math.pi + step * (k0 + (k1 - k0) * rng.random(len(s)))
    solve = Solver.of_hand(right_hand, rot)
    everyone = np.arange(len(s))
    q, ok = solve(everyone, np.full(len(s), -0.5 * math.pi), np.asarray(right_hand.set_points))
    for level in np.arange(-0.5 * math.pi, inc.max(), math.radians(0.1))[1:]:
        m = np.nonzero(inc > level - math.radians(0.1))[0]
        q[m], ok_m = solve(m, np.minimum(level, inc[m]), q[m])
        assert ok_m.all()
    q, ok = solve(everyone, inc, q)
    ref = core.steady_states(right_hand, inc, rot)
    err = np.degrees(np.abs(ref - q)).max(axis=1)
    assert np.median(np.degrees(np.abs(ref[:, None] - ref[None])).max(axis=2)) > 5.0  # not one pose everywhere
    assert err.max() < 0.01, np.sort(err)[-5:]


def test_grid_nodes_are_steady_states(right_model, right_hand):
    inc = right_model.inclinations[::15, ::37].ravel()
    rot = right_model.rotations[::15, ::37].ravel()
    ref = core.steady_states(right_hand, inc, rot)
    assert np.degrees(np.abs(right_model.lookup_many(inc, rot) - ref)).max() < 1e-4


def test_lookup_scalar_matches_vector_and_wraps(right_model):
    inc, rot = sphere_points(300, seed=9)
    many = right_model.lookup_many(inc, rot)
    one = np.array([right_model.lookup(i, r) for i, r in zip(inc, rot)])
    assert np.allclose(many, one, atol=1e-12)
    # +-180 degrees is one place; rotation wraps every 360.
    for i in (-1.0, 0.0, 0.5):
        a = right_model.lookup(i, math.pi - 1e-9)
        b = right_model.lookup(i, -math.pi + 1e-9)
        assert np.degrees(np.abs(a - b)).max() < 1e-3
        assert np.allclose(right_model.lookup(i, 0.3), right_model.lookup(i, 0.3 + 2 * math.pi))


def test_lookup_is_continuous_at_the_poles(right_model):
    for pole in (-math.pi / 2, math.pi / 2):
        poses = right_model.lookup_many(np.full(36, pole), np.linspace(-math.pi, math.pi, 36, endpoint=False))
        assert np.degrees(np.ptp(poses, axis=0)).max() < 1e-6
        near = right_model.lookup_many(np.full(36, pole - np.sign(pole) * 1e-4), np.linspace(-3, 3, 36))
        assert np.degrees(np.abs(near - poses[0])).max() < 0.05


def test_interpolation_uses_the_samples_actual_coordinates():
    # A grid whose samples sit off their nominal places, holding a linear
    # function of their actual coordinates, is reconstructed exactly.
    inc, rot = sampling.grid_axes(10)
    I, R = np.meshgrid(inc, rot, indexing="ij")
    rng = np.random.default_rng(1)
    I2 = I + rng.uniform(-0.02, 0.02, I.shape)
    R2 = R + rng.uniform(-0.02, 0.02, R.shape)
    I2[0], I2[-1] = inc[0], inc[-1]
    A = np.zeros(I.shape + (23,))
    A[..., 0] = 0.3 * I2 + 0.1
    A[..., 1] = np.sin(R2)  # smooth and periodic: only approximately linear
    hand = core.TunedHand(geometry=core.default_hand(), set_points=(0.0,) * 23, stiffness=(1.0,) * 23,
                          damping=(0.1,) * 23, damping_factors={}, ranges=tuple(core.joint_ranges()))
    km = kinematic_model.KinematicModel(hand=hand, inclinations=I2, rotations=R2, angles=A, step_deg=10.0,
                                        sampler="sweep")
    qi = rng.uniform(-1.3, 1.3, 200)
    qr = rng.uniform(-3.1, 3.1, 200)
    got = km.lookup_many(qi, qr)
    assert np.allclose(got[:, 0], 0.3 * qi + 0.1, atol=1e-12)
    assert np.abs(got[:, 1] - np.sin(qr)).max() < 0.02


def test_left_model_mirrors_right(right_model, left_hand):
    left = core.sample(left_hand, rotation_step_deg=6)
    inc, rot = sphere_points(200, seed=3)
    a = right_model.lookup_many(inc, rot)
    b = left.lookup_many(inc, -rot)
    # compare away from the bistable palm-up band, where the two grids' snaps differ by a cell
    calm = np.abs(np.abs(rot) - math.pi) > 1.2
    assert np.degrees(np.abs(a - b))[calm].max() < 1.0


# --- the sweep sampler ---------------------------------------------------------


def test_sweep_sampler_stores_actual_orientations_near_the_static_grid(right_hand):
    sweep = core.sample(right_hand, method="sweep", rotation_step_deg=30)
    static = core.sample(right_hand, method="static", rotation_step_deg=30)
    assert sweep.sampler == "sweep" and sweep.shape == static.shape
    # The measured orientation lies within a fraction of a degree of the target.
    assert np.degrees(np.abs(sweep.inclinations - static.inclinations)).max() < 0.5
    d_rot = np.remainder(sweep.rotations - static.rotations + math.pi, 2 * math.pi) - math.pi
    assert np.degrees(np.abs(d_rot)).max() < 0.5
    diff = np.degrees(np.abs(sweep.angles - static.angles))
    # Residual inertia of the 8 s sweep: small but not zero.
    assert 0.0 < np.median(diff) < 0.5


# --- storage -------------------------------------------------------------------


def test_save_and_load_round_trip(right_model, tmp_path):
    path = tmp_path / "hand.rhand"
    right_model.save(path)
    back = core.load_model(path)
    assert back.shape == right_model.shape and back.sampler == "static" and back.step_deg == 2.0
    assert np.allclose(back.angles, right_model.angles, atol=1e-6)  # stored as float32
    assert back.hand.stiffness == right_model.hand.stiffness
    assert back.hand.report["damping_factors_s"] == right_model.hand.report["damping_factors_s"]
    inc, rot = sphere_points(50, seed=1)
    assert np.allclose(back.lookup_many(inc, rot), right_model.lookup_many(inc, rot), atol=1e-5)


def test_models_are_stored_uncompressed_and_deflated_ones_still_load(right_model):
    import io

    data = right_model.to_bytes()
    with zipfile.ZipFile(io.BytesIO(data)) as z:
        assert {i.compress_type for i in z.infolist()} == {zipfile.ZIP_STORED}
    # A model written before (its members deflated) reads the same.
    deflated = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(data)) as src, zipfile.ZipFile(deflated, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            dst.writestr(info.filename, src.read(info))
    assert len(deflated.getvalue()) < len(data)
    old = kinematic_model.model_from_bytes(deflated.getvalue())
    assert np.array_equal(old.angles, kinematic_model.model_from_bytes(data).angles)


def test_load_refuses_broken_files(right_model, tmp_path):
    good = right_model.to_bytes()
    cases = {
        "truncated": good[: len(good) // 2],
        "garbage": b"not a model at all",
        "flipped": good[:2000] + bytes([good[2000] ^ 0xFF]) + good[2001:],
    }
    for name, data in cases.items():
        p = tmp_path / f"{name}.rhand"
        p.write_bytes(data)
        with pytest.raises(core.ModelFileError) as e:
            core.load_model(p)
        msg = str(e.value)
        assert msg.endswith(".") and "\n" not in msg, msg
    with pytest.raises(core.ModelFileError, match="does not exist"):
        core.load_model(tmp_path / "missing.rhand")


def rewrite(model_bytes, tmp_path, edit_meta=None, edit_arrays=None):
    import io
    import json

    with np.load(io.BytesIO(model_bytes)) as z:
        arrays = {k: np.array(z[k]) for k in z.files}
    meta = json.loads(str(arrays.pop("metadata")))
    if edit_meta:
        edit_meta(meta)
    if edit_arrays:
        edit_arrays(arrays)
    p = tmp_path / "edited.rhand"
    with open(p, "wb") as f:
        np.savez(f, metadata=np.array(json.dumps(meta)), **arrays)
    return p


def test_load_refuses_future_versions_and_bad_shapes(right_model, tmp_path):
    data = right_model.to_bytes()
    p = rewrite(data, tmp_path, edit_meta=lambda m: m.update(format_version=kinematic_model.FORMAT_VERSION + 1))
    with pytest.raises(core.ModelFileError, match="newer"):
        core.load_model(p)
    p = rewrite(data, tmp_path, edit_arrays=lambda a: a.update(angles=a["angles"][:, :-1]))
    with pytest.raises(core.ModelFileError, match="wrong shape"):
        core.load_model(p)
    p = rewrite(data, tmp_path, edit_arrays=lambda a: a["angles"].__setitem__((3, 3, 3), 0.5))
    with pytest.raises(core.ModelFileError, match="checksum"):
        core.load_model(p)
    p = rewrite(data, tmp_path, edit_meta=lambda m: m.update(dof_names=m["dof_names"][::-1]))
    with pytest.raises(core.ModelFileError, match="joints"):
        core.load_model(p)
    p = rewrite(data, tmp_path, edit_meta=lambda m: m.update(format_version=1))
    with pytest.raises(core.ModelFileError, match="older Relaxed Hand; rebuild"):
        core.load_model(p)
    # Fine columns cut short, with a checksum to match: refused as inconsistent.
    import json

    def cut(a):
        a["fine_angles"] = a["fine_angles"][:, :, :-1]

    p = rewrite(data, tmp_path, edit_arrays=cut)
    z = dict(np.load(p))
    meta = json.loads(str(z.pop("metadata")))
    meta["checksum_sha256"] = kinematic_model._checksum(*(z[k] for k in kinematic_model._ARRAYS))
    with open(p, "wb") as f:
        np.savez(f, metadata=np.array(json.dumps(meta)), **z)
    with pytest.raises(core.ModelFileError, match="fine columns are inconsistent"):
        core.load_model(p)


def test_model_file_is_a_zip_with_metadata(right_model, tmp_path):
    import json

    p = right_model.save(tmp_path / "m.rhand")
    with zipfile.ZipFile(p) as z:
        assert {"inclinations.npy", "rotations.npy", "angles.npy", "metadata.npy"} <= set(z.namelist())
    meta = json.loads(str(np.load(p)["metadata"]))
    assert meta["units"]["angles"] == "rad" and meta["dof_names"] == list(core.DOF_NAMES)
    assert meta["grid"]["step_deg"] == 2.0 and meta["sampler"] == "static"
    assert meta["hand"]["geometry"]["side"] == "right"


def test_threaded_solves_equal_serial_ones(right_hand, monkeypatch):
    # Large batches of equilibria are split across threads; every member's
    # result is its own, so the split changes nothing, bit for bit.
    from relaxed_hand_addon.core.folds import branches

    rng = np.random.default_rng(11)
    n = 4 * branches.PARALLEL_MIN
    solve = branches.Solver.of_hand(right_hand, rng.uniform(-math.pi, math.pi, n))
    levels = rng.uniform(-1.5, 1.5, n)
    start = np.broadcast_to(right_hand.set_points, (n, core.N_DOF))
    monkeypatch.setattr(branches, "WORKERS", 4)
    threaded = solve(np.arange(n), levels, start)
    monkeypatch.setattr(branches, "WORKERS", 1)
    serial = solve(np.arange(n), levels, start)
    assert np.array_equal(threaded[0], serial[0]) and np.array_equal(threaded[1], serial[1])
    assert serial[1].all()


@pytest.mark.parametrize("factor", [0.1, 0.12])
def test_the_papers_hand_of_a_tiny_character_builds(factor):
    """A character imported at a tenth of life size (a 1.9 cm hand, a Mixamo soldier at 0.18 m):
    the paper's bistable hand builds, where Newton used to stall crossing a snap, and its lookup
    agrees with its steady states."""
    from relaxed_hand_addon.core.hand.geometry import scaled

    hand = scaled(core.default_hand("right"), factor)
    km = core.build(hand, passive="paper", rotation_step_deg=10)
    inc, rot = np.radians([-60.0, 0.0, 30.0]), np.radians([0.0, 90.0, 45.0])
    q = km.lookup_many(inc, rot)
    assert np.all(np.isfinite(km.angles)) and np.all(np.isfinite(q))
    assert np.degrees(np.max(np.abs(q - core.steady_states(km.hand, inc, rot)))) < 3.0
