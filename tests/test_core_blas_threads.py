"""NumPy's OpenBLAS runs on one thread while the statics run, and the caller's setting comes back."""

import numpy as np

from relaxed_hand_addon import core
from relaxed_hand_addon.core import blas_threads
from relaxed_hand_addon.core.folds import branches


def test_single_threaded_sets_one_thread_and_restores():
    before = blas_threads.blas_threads()
    assert before, "NumPy's OpenBLAS was not found"
    with blas_threads.single_threaded():
        assert blas_threads.blas_threads() == [1] * len(before)
        with blas_threads.single_threaded():
            assert blas_threads.blas_threads() == [1] * len(before)
        assert blas_threads.blas_threads() == [1] * len(before)
    assert blas_threads.blas_threads() == before


def test_restored_after_an_error():
    before = blas_threads.blas_threads()
    try:
        with blas_threads.single_threaded():
            raise ValueError("boom")
    except ValueError:
        pass
    assert blas_threads.blas_threads() == before


def test_tuning_sampling_and_steady_states_run_on_one_blas_thread(monkeypatch):
    seen = []
    original = branches.equilibrium

    def recording(*args, **kwargs):
        seen.append(tuple(blas_threads.blas_threads()))
        return original(*args, **kwargs)

    monkeypatch.setattr(branches, "equilibrium", recording)
    before = blas_threads.blas_threads()
    hand = core.tune(core.default_hand(), passive="paper")
    km = core.sample(hand, rotation_step_deg=10)
    core.steady_states(hand, np.array([0.3]), np.array([2.5]))
    assert km.angles.shape == (19, 36, 23)
    assert seen and all(s == (1,) * len(before) for s in seen)
    assert blas_threads.blas_threads() == before
