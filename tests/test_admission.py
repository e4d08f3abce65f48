"""The admission rule (lain.decisions.candidates and commit, lain.decision_kernels.admit_task): a hand-computed case, and its numpy reference and
compiled twin equal bit for bit on random queues and tasks."""
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from numba import njit

from lain.decision_kernels import EXACT, admit_task
from lain.decisions import candidates, commit


@njit(**EXACT)
def _admit_in_order(q, serve, up, deadline, t0, work, n_up, cap):
    """The compiled twin over tasks in order, each admitted into its queue before the next."""
    n = q.size
    t_cp, ok = np.empty(n), np.zeros(n, np.bool_)
    for i in range(n):
        t_cp[i], _, _, ok[i] = admit_task(q[i], serve[i], up[i], deadline[i], t0, work, n_up,
                                          cap, True)
    return t_cp, ok


def _numpy_in_order(q, serve, up, deadline, t0, work, n_up, cap):
    """The numpy reference, one task at a time in the same order."""
    t_cp, ok = np.empty(q.size), np.zeros(q.size, bool)
    for i in range(q.size):
        sel = np.array([q[i]])
        c = candidates(work[sel], n_up[sel], cap[sel], serve[i:i + 1], up[i:i + 1],
                       deadline[i:i + 1], t0)
        commit(work, n_up, cap, (sel,), c, c.ok)
        t_cp[i], ok[i] = c.t_cp[0], c.ok[0]
    return t_cp, ok


def test_two_uploads_by_hand():
    # One node, W = 1 s at t0 = 10 s. Task A: compute 0.5 s, full-band upload 1 s, deadline
    # 13 s: t_cp = 10 + 1 + 0.5 + 1 * 1 = 12.5 <= 13, admitted; the cap becomes
    # (13 - 11.5) / 1 = 1.5 uploads. Task B: compute 0.2 s, upload 0.5 s, deadline 20 s:
    # n' = 2 > 1.5, refused although it would finish at 10 + 1.7 + 2 * 0.5 = 12.7 s.
    work, n_up, cap = np.array([1.0]), np.zeros(1), np.full(1, np.inf)
    t_cp, ok = _numpy_in_order(np.array([0, 0]), np.array([0.5, 0.2]), np.array([1.0, 0.5]),
                               np.array([13.0, 20.0]), 10.0, work, n_up, cap)
    np.testing.assert_allclose(t_cp, [12.5, 12.7])
    assert ok.tolist() == [True, False]
    assert work[0] == 1.5 and n_up[0] == 1 and cap[0] == pytest.approx(1.5)


def test_a_local_task_leaves_the_uploads_alone():
    work, n_up, cap = np.array([0.0]), np.array([2.0]), np.array([2.0])
    t_cp, ok = _numpy_in_order(np.array([0]), np.array([0.3]), np.array([0.0]),
                               np.array([5.0]), 4.0, work, n_up, cap)
    assert ok[0] and t_cp[0] == pytest.approx(4.3)
    assert n_up[0] == 2 and cap[0] == 2.0 and work[0] == pytest.approx(0.3)


@given(seed=st.integers(0, 10_000), n=st.integers(1, 40), queues=st.integers(1, 4))
def test_numpy_reference_and_compiled_twin_agree_bit_for_bit(seed, n, queues):
    rng = np.random.default_rng(seed)
    q = rng.integers(0, queues, n)
    serve = rng.uniform(0.01, 0.8, n)
    up = np.where(rng.random(n) < 0.7, rng.uniform(0.01, 0.6, n), 0.0)
    deadline = 3.0 + rng.uniform(0.0, 3.0, n)
    work0 = rng.uniform(0.0, 1.5, queues)
    states = [(work0.copy(), np.zeros(queues), np.full(queues, np.inf)) for _ in range(2)]
    ref = _numpy_in_order(q, serve, up, deadline, 3.0, *states[0])
    twin = _admit_in_order(q, serve, up, deadline, 3.0, *states[1])
    for a, b in zip(ref + states[0], twin + states[1]):
        np.testing.assert_array_equal(a, b)
