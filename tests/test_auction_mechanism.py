"""Tests for the mechanism section of lain.auction: VCG against brute force, truthfulness,
the paper's greedy Alg. 2 and its counterexample, and the energy-optimal speed."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize_scalar

from lain.auction import GREEDY_COUNTEREXAMPLE, paper_greedy, vcg, vcg_assignment
from lain.energy import energy_optimal_speed, flight_energy_per_metre

pytestmark = pytest.mark.no_kernels        # runs none of lain's numba kernels (tests/conftest.py)

TOL = 1e-9
FAST = settings(max_examples=60, deadline=None)


# --- brute force ------------------------------------------------------------------------


def as_3d(values: np.ndarray, capacity) -> np.ndarray:
    """2-D values mean the same value in every place: broadcast to the largest capacity."""
    if values.ndim == 3:
        return values
    k = int(np.max(capacity))
    return np.repeat(values[:, :, None], k, axis=2)


def area_value(v3: np.ndarray, m: int, uavs: tuple[int, ...]) -> float:
    """Best way to give places 0..n-1 of area m to these UAVs (every permutation)."""
    return max(
        (sum(v3[u, m, k] for k, u in enumerate(perm)) for perm in itertools.permutations(uavs)),
        default=0.0,
    )


def assignment_value(v3: np.ndarray, assignment) -> float:
    """True welfare of an area assignment, places filled in order, best placement."""
    return sum(
        area_value(v3, m, tuple(np.flatnonzero(np.asarray(assignment) == m)))
        for m in range(v3.shape[1])
    )


def brute_welfare(v3: np.ndarray, capacity, uavs) -> float:
    """Optimal welfare with only `uavs`: each goes to an area or stays out (-1)."""
    n_area = v3.shape[1]
    cap = np.broadcast_to(capacity, (n_area,))
    best = 0.0
    uavs = list(uavs)
    for choice in itertools.product(range(-1, n_area), repeat=len(uavs)):
        choice = np.array(choice, dtype=int)
        if np.any(np.bincount(choice[choice >= 0], minlength=n_area) > cap):
            continue
        full = np.full(v3.shape[0], -1)
        full[uavs] = choice
        best = max(best, assignment_value(v3, full))
    return best


def true_utility(true3: np.ndarray, result, i: int) -> float:
    if result.assignment[i] < 0:
        return -result.prices[i]
    return true3[i, result.assignment[i], result.places[i]] - result.prices[i]


# --- instances --------------------------------------------------------------------------


@st.composite
def instances(draw, ndims=(2, 3)):
    """Small instances with quarter-integer values (exact in binary, plenty of ties)."""
    n_uav = draw(st.integers(1, 5))
    n_area = draw(st.integers(1, 3))
    cap = np.array(draw(st.lists(st.integers(1, 3), min_size=n_area, max_size=n_area)))
    capacity = int(cap[0]) if draw(st.booleans()) else cap  # scalar or per-area
    k = int(np.max(capacity))
    ints = st.integers(-20, 40)
    first = np.array(draw(st.lists(ints, min_size=n_uav * n_area, max_size=n_uav * n_area)))
    first = first.reshape(n_uav, n_area) / 4.0
    if draw(st.sampled_from(ndims)) == 2:
        return first, capacity
    n_inc = n_uav * n_area * (k - 1)
    inc = np.array(draw(st.lists(st.integers(0, 16), min_size=n_inc, max_size=n_inc)))
    drop = np.cumsum(inc.reshape(n_uav, n_area, k - 1) / 4.0, axis=2)
    return np.concatenate([first[:, :, None], first[:, :, None] - drop], axis=2), capacity


def check_feasible(result, v3: np.ndarray, capacity) -> None:
    n_uav, n_area = v3.shape[:2]
    cap = np.broadcast_to(capacity, (n_area,))
    a = result.assignment
    assert a.shape == (n_uav,) and np.all((a >= -1) & (a < n_area))
    assert np.all(np.bincount(a[a >= 0], minlength=n_area) <= cap)
    for m in range(n_area):  # places 0..n-1, each once
        assert sorted(result.places[a == m]) == list(range(np.sum(a == m)))
    out = a < 0
    assert np.all(result.places[out] == -1)
    assert np.all(result.values_won[out] == 0) and np.all(result.prices[out] == 0)
    won = np.flatnonzero(~out)
    assert np.allclose(result.values_won[won], v3[won, a[won], result.places[won]])
    assert result.welfare == pytest.approx(result.values_won.sum(), abs=TOL)


# --- vcg --------------------------------------------------------------------------------


@FAST
@given(instances())
def test_vcg_welfare_matches_brute_force(inst):
    values, capacity = inst
    v3 = as_3d(values, capacity)
    result = vcg(values, capacity)
    check_feasible(result, v3, capacity)
    opt = brute_welfare(v3, capacity, range(len(values)))
    assert result.welfare == pytest.approx(opt, abs=TOL)
    # The stated welfare is what the area assignment is really worth.
    assert assignment_value(v3, result.assignment) == pytest.approx(opt, abs=TOL)
    assert np.array_equal(vcg_assignment(values, capacity), result.assignment)


@FAST
@given(instances())
def test_vcg_prices_are_clarke_pivot(inst):
    values, capacity = inst
    v3 = as_3d(values, capacity)
    n_uav = len(values)
    result = vcg(values, capacity)
    opt = brute_welfare(v3, capacity, range(n_uav))
    for i in range(n_uav):
        others = [j for j in range(n_uav) if j != i]
        pivot = brute_welfare(v3, capacity, others) - (opt - result.values_won[i])
        assert result.prices[i] == pytest.approx(pivot, abs=1e-7)
    assert np.all(result.prices >= -TOL)
    assert np.all(result.prices <= result.values_won + TOL)  # individual rationality
    assert np.all(result.prices[result.assignment < 0] == 0)


@pytest.mark.parametrize("n_uav, n_area, cap", [(40, 5, 4), (15, 6, 3), (30, 4, [0, 2, 9, 30])])
def test_vcg_prices_match_explicit_resolve(n_uav, n_area, cap):
    """Larger instances (brute force is out of reach): W(N \\ {i}) by re-running vcg."""
    rng = np.random.default_rng(n_uav)
    k = int(np.max(cap))
    values = rng.normal(1.0, 2.0, (n_uav, n_area, 1)) - np.cumsum(
        rng.exponential(1.0, (n_uav, n_area, k)), axis=2
    )
    result = vcg(values, cap)
    assert np.all(result.prices >= -TOL) and np.all(result.prices <= result.values_won + TOL)
    for i in range(n_uav):
        without = vcg(np.delete(values, i, axis=0), cap).welfare
        assert result.prices[i] == pytest.approx(
            without - (result.welfare - result.values_won[i]), abs=1e-7
        )


def misreports(row: np.ndarray, rng: np.random.Generator) -> list[np.ndarray]:
    """Shaded, inflated, areas permuted, random, all negative (all non-increasing in k)."""
    rand = rng.normal(0, 5, row.shape[:1])
    if row.ndim == 2:
        rand = rand[:, None] - np.cumsum(rng.exponential(2.0, row.shape), axis=1)
    return [
        0.5 * row,
        2.0 * row,
        row[rng.permutation(row.shape[0])],
        rand,
        row - row.max() - 1.0,  # all negative, same shape of preferences
    ]


@FAST
@given(instances(), st.integers(0, 2**32 - 1))
def test_vcg_is_truthful(inst, seed):
    values, capacity = inst
    true3 = as_3d(values, capacity)
    rng = np.random.default_rng(seed)
    truthful = vcg(values, capacity)
    for i in range(len(values)):
        honest = true_utility(true3, truthful, i)
        assert honest >= -TOL
        for lie in misreports(values[i], rng):
            reported = values.copy()
            reported[i] = lie
            gained = true_utility(true3, vcg(reported, capacity), i) - honest
            assert gained <= TOL, (i, lie)


def test_all_negative_uav_stays_unassigned_and_capacity_holds():
    values = np.array([[5.0, 4.0], [3.0, 6.0], [-1.0, -0.5], [2.0, 2.0], [1.0, 7.0]])
    result = vcg(values, [1, 2])
    assert result.assignment[2] == -1 and result.prices[2] == 0
    assert np.all(np.bincount(result.assignment[result.assignment >= 0], minlength=2) <= [1, 2])
    # All places full: the lowest-value UAV is left out even though its values are positive.
    assert np.sum(result.assignment >= 0) == 3 and result.assignment[3] == -1
    assert result.welfare == 5.0 + 6.0 + 7.0
    assert np.array_equal(vcg_assignment(values, 0), np.full(5, -1))


def test_vcg_fills_places_in_order_with_ties():
    # On this tie-heavy instance scipy's raw solution puts the one UAV of area 0 in place 2.
    values = np.array([[1.0, 2.0], [1.0, 2.0], [0.0, 2.0], [1.0, 2.0]])
    result = vcg(values, 3)
    check_feasible(result, as_3d(values, 3), 3)
    assert result.welfare == 7.0


def test_vcg_is_deterministic_with_ties():
    values = np.ones((4, 3, 2))
    first, second = vcg(values, 2), vcg(values, 2)
    for field in ("assignment", "prices", "values_won", "places"):
        assert np.array_equal(getattr(first, field), getattr(second, field))


@pytest.mark.parametrize(
    "values, capacity",
    [
        (np.ones(3), 1),  # 1-D
        (np.ones((2, 3, 2, 1)), 1),  # 4-D
        (np.ones((2, 3)), -1),  # negative capacity
        (np.ones((2, 3)), [1, 2]),  # wrong number of capacities
        (np.ones((2, 3)), [1, -2, 0]),
        (np.ones((2, 3)), 1.5),  # not an integer
        (np.ones((2, 3, 2)), 3),  # fewer places than capacity
        (np.array([[[1.0, 2.0]]]), 2),  # increasing in k
        (np.array([[np.nan]]), 1),
    ],
)
def test_vcg_rejects_bad_input(values, capacity):
    with pytest.raises(ValueError):
        vcg(values, capacity)


# --- paper_greedy -----------------------------------------------------------------------


def test_paper_greedy_hand_example():
    values = np.array([[3.0, 5.0, 5.0], [2.0, 1.0, 0.0], [-1.0, -4.0, -2.0]])
    result = paper_greedy(values)
    assert result.assignment.tolist() == [1, 0, 0]  # UAV 0: tie 5 = 5 goes to area 1
    assert result.values_won.tolist() == [5.0, 2.0, -1.0]
    assert result.welfare == 6.0  # U_N = 5 + 2 - 1
    # Eq. 34: U_N - U_{N\u} = 6 - 1, 6 - 4, 6 - 7; UAV 2 takes a negative area and is paid.
    assert result.prices.tolist() == [5.0, 2.0, -1.0]
    assert paper_greedy(values[:, :, None]).assignment.tolist() == [1, 0, 0]


def test_greedy_counterexample_not_optimal():
    values, capacity = GREEDY_COUNTEREXAMPLE["values"], GREEDY_COUNTEREXAMPLE["capacity"]
    greedy = paper_greedy(values)
    assert greedy.assignment.tolist() == [0, 0, 0]  # everyone crowds into area 0
    greedy_true = assignment_value(values, greedy.assignment)
    optimum = brute_welfare(values, capacity, range(len(values)))
    assert greedy_true == GREEDY_COUNTEREXAMPLE["greedy_welfare"]
    assert optimum == GREEDY_COUNTEREXAMPLE["optimal_welfare"]
    assert greedy_true < optimum
    assert vcg(values, capacity).welfare == optimum


def test_greedy_counterexample_not_truthful():
    values = GREEDY_COUNTEREXAMPLE["values"]
    capacity = GREEDY_COUNTEREXAMPLE["capacity"]
    # Greedy values every UAV at place 0, so its own notion of true utility is values[u, m, 0].
    honest = paper_greedy(values)
    shaded = values.copy()
    shaded[0] *= 0.5
    lying = paper_greedy(shaded)
    assert lying.assignment[0] == honest.assignment[0]
    gain = (values[0, lying.assignment[0], 0] - lying.prices[0]) - (
        values[0, honest.assignment[0], 0] - honest.prices[0]
    )
    assert gain == 5.0
    # The same lie does not pay under VCG.
    true_vcg = vcg(values, capacity)
    assert true_utility(values, vcg(shaded, capacity), 0) <= true_utility(values, true_vcg, 0) + TOL


# --- flight energy ----------------------------------------------------------------------


@pytest.mark.parametrize(
    "p_hov, p_max, p_stop, v_max",
    [(35.0, 60.0, 10.0, 15.0), (5.0, 100.0, 20.0, 25.0), (80.0, 50.0, 70.0, 10.0), (1.0, 2.0, 1.0, 3.0)],
)
def test_energy_optimal_speed_matches_numeric(p_hov, p_max, p_stop, v_max):
    params = (p_hov, p_max, p_stop, v_max)
    numeric = minimize_scalar(
        flight_energy_per_metre, bounds=(0.1, v_max), args=params, method="bounded",
        options={"xatol": 1e-8},
    )
    best = energy_optimal_speed(*params)
    assert best == pytest.approx(numeric.x, abs=1e-4)
    assert flight_energy_per_metre(best, *params) <= numeric.fun + 1e-12


def test_energy_optimal_speed_defaults_and_errors():
    assert energy_optimal_speed(35.0, 60, 10, 15) == 15.0
    e = flight_energy_per_metre(np.array([5.0, 15.0]), 35.0, 60, 10, 15)
    assert np.allclose(e, [35 / 5 + 50 / 15, 35 / 15 + 50 / 15])
    with pytest.raises(ValueError):
        energy_optimal_speed(-1.0, 60, 10, 15)
    with pytest.raises(ValueError):
        flight_energy_per_metre(0.0, 35.0, 60, 10, 15)
