"""Auctions that assign UAVs to service areas.

The mechanism only: the exact VCG auction (welfare-maximising assignment of UAVs to
(area, place) slots plus Clarke-pivot payments) and the paper's greedy Alg. 2 taken
literally (for comparison: it is neither optimal nor truthful, see
``GREEDY_COUNTEREXAMPLE``). The bids (Alg. 1) and the env-facing assigners are in
lain/assigners.py; the cruise speed in lain/energy.py.

Conventions: ``values[u, m, k]`` is UAV u's value for being the (k+1)-th UAV in area m
(non-increasing in k); a 2-D ``values[u, m]`` means the same value for every place.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import linear_sum_assignment

# --- mechanism ---


@dataclass(frozen=True)
class AuctionResult:
    """Outcome of an auction over U UAVs.

    assignment: int (U,), area index per UAV, -1 = unassigned.
    prices:     float (U,), payment per UAV, 0 for unassigned.
    welfare:    sum of the assigned UAVs' (reported) values.
    values_won: float (U,), each UAV's reported value in the place it got, 0 if unassigned.
    places:     int (U,), the place k in its area (it is valued at ``values[u, m, k]``),
                -1 if unassigned. Needed to evaluate true utilities with place-dependent values.
    """

    assignment: np.ndarray
    prices: np.ndarray
    welfare: float
    values_won: np.ndarray
    places: np.ndarray


@dataclass(frozen=True)
class _Slots:
    """A validated instance flattened to one column per (area, place) slot."""

    gains: np.ndarray  # (U, P): value of UAV u in slot j
    area: np.ndarray  # (P,): area of slot j
    start: np.ndarray  # (M,): first slot of each area; slot of (m, k) is start[m] + k


def _slots(values: ArrayLike, capacity: ArrayLike) -> _Slots:
    v = np.asarray(values, dtype=float)
    if v.ndim not in (2, 3):
        raise ValueError(f"values must be 2-D (U, M) or 3-D (U, M, K); got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError("values must be finite")
    n_uav, n_area = v.shape[:2]

    cap = np.asarray(capacity)
    if cap.ndim == 0:
        cap = np.full(n_area, cap)
    if cap.shape != (n_area,):
        raise ValueError(
            f"capacity must be an int or have shape ({n_area},) (one per area); got shape {cap.shape}"
        )
    if cap.dtype == bool or not np.all(np.mod(cap, 1) == 0):
        raise ValueError(f"capacity must hold integers; got {cap!r}")
    cap = cap.astype(np.int64)
    if np.any(cap < 0):
        raise ValueError(f"capacity must be non-negative; got {cap.tolist()}")

    k_max = int(cap.max()) if n_area else 0
    if v.ndim == 2:
        v = np.broadcast_to(v[:, :, None], (n_uav, n_area, k_max))
    elif v.shape[2] < k_max:
        raise ValueError(
            f"values has {v.shape[2]} places per area but capacity needs {k_max} (shape {v.shape})"
        )
    # Place-filling-in-order is only optimal if later places are worth no more than earlier ones.
    used = np.arange(1, k_max)[None, :] < cap[:, None]  # (M, k_max - 1): pair (k-1, k) both in use
    if np.any((np.diff(v[:, :, :k_max], axis=2) > 0) & used):
        raise ValueError("values[u, m, k] must be non-increasing in k over the places in use")

    start = np.cumsum(cap) - cap
    area = np.repeat(np.arange(n_area), cap)
    place = np.arange(area.size) - start[area]
    return _Slots(gains=v[:, area, place], area=area, start=start)


def _solve(s: _Slots) -> np.ndarray:
    """Welfare-maximising slot per UAV (-1 = unassigned), places in each area filled in order.

    One rectangular assignment problem over the P slot columns plus U zero-valued "stay
    unassigned" columns, so a UAV is left out when every slot it could get is worth < 0.
    Ties are broken deterministically: scipy's solver is deterministic for a given matrix,
    and the slots of an area are then renumbered 0, 1, ... in the solver's order.
    """
    n_uav, n_slot = s.gains.shape
    gain = np.hstack([s.gains, np.zeros((n_uav, n_uav))])
    _, col = linear_sum_assignment(gain, maximize=True)
    slot = np.where(col < n_slot, col, -1)

    # With ties the solver may skip a place (use k=1 with k=0 empty); since values are
    # non-increasing in k, moving UAVs down to the lowest free places cannot lose welfare.
    won = np.flatnonzero(slot >= 0)
    won = won[np.argsort(slot[won], kind="stable")]  # sorted by (area, place)
    area = s.area[slot[won]]
    rank = np.arange(won.size) - np.searchsorted(area, area, side="left")
    slot[won] = s.start[area] + rank
    return slot


def _areas(s: _Slots, slot: np.ndarray) -> np.ndarray:
    assignment = np.full(slot.size, -1)
    won = slot >= 0
    assignment[won] = s.area[slot[won]]
    return assignment


def _clarke_prices(gains: np.ndarray, slot: np.ndarray) -> np.ndarray:
    """Clarke-pivot payments W(N \\ {i}) - (W(N) - v_i) for an optimal slot assignment.

    Instead of re-solving U assignment problems (too slow for U = 200), use the classic
    result for the assignment game (Leonard 1983, JPE 91(3); Shapley & Shubik 1971): the
    VCG payment of a winner equals the *minimum* Walrasian price of the slot it wins, and a
    loser pays 0. Minimum Walrasian prices are the least p >= 0 with
        p_j >= p_a + v_ij - v_ia   for each winner i holding slot a (i must not envy slot j),
        p_j >= v_kj                for each loser k (k must not want slot j),
    i.e. longest-path distances in a graph with no positive cycles (the assignment is
    optimal), which Bellman-Ford finds in at most (#winners + 1) vectorised rounds.
    The tests cross-check this against brute force and against explicit re-solving.
    """
    n_uav, n_slot = gains.shape
    prices = np.zeros(n_uav)
    winners = np.flatnonzero(slot >= 0)
    if winners.size == 0:
        return prices
    held = slot[winners]

    p = np.zeros(n_slot)
    losers = slot < 0
    if losers.any():
        p = np.maximum(p, gains[losers].max(axis=0))
    envy = gains[winners] - gains[winners, held][:, None]  # (A, P): i's gain from moving to j
    for _ in range(winners.size + 1):
        new = np.maximum(p, (p[held][:, None] + envy).max(axis=0))
        if np.array_equal(new, p):
            break
        p = new
    prices[winners] = p[held]
    return prices


def vcg_assignment(values: ArrayLike, capacity: ArrayLike) -> np.ndarray:
    """Welfare-maximising area per UAV (-1 = unassigned), without computing prices.

    ``values``: (U, M) or (U, M, K), ``values[u, m, k]`` = u's value as the (k+1)-th UAV in
    area m, non-increasing in k. ``capacity``: int or int array (M,) of places per area.
    Exact: one ``linear_sum_assignment`` on a U x (sum(capacity) + U) matrix.
    """
    s = _slots(values, capacity)
    return _areas(s, _solve(s))


def vcg(values: ArrayLike, capacity: ArrayLike) -> AuctionResult:
    """Exact VCG auction: welfare-maximising assignment and Clarke-pivot payments.

    Same inputs as :func:`vcg_assignment` (and the same assignment). The price of UAV i is
    p_i = W(N \\ {i}) - (W(N) - v_i), W(S) being the optimal welfare with only the UAVs in S
    and v_i i's value in the chosen outcome; so 0 <= p_i <= v_i for winners, losers pay 0,
    and reporting true values is a dominant strategy (for any welfare-maximising tie-break).
    """
    s = _slots(values, capacity)
    slot = _solve(s)
    won = slot >= 0
    n_uav = slot.size
    values_won = np.zeros(n_uav)
    values_won[won] = s.gains[np.flatnonzero(won), slot[won]]
    assignment = _areas(s, slot)
    places = np.full(n_uav, -1)
    places[won] = slot[won] - s.start[assignment[won]]
    return AuctionResult(
        assignment=assignment,
        prices=_clarke_prices(s.gains, slot),
        welfare=float(values_won.sum()),
        values_won=values_won,
        places=places,
    )


def paper_greedy(values: ArrayLike) -> AuctionResult:
    """The paper's Alg. 2 as written (for comparison; not VCG).

    Each UAV independently takes its own argmax area over ``values[u, :]`` (ties to the lowest
    area index), with no capacity and even when every value is negative; 3-D values are read
    at place 0, i.e. every UAV is valued as if it were alone in its area (``places`` is 0).
    System utility U_N = sum of the UAVs' values at their chosen areas (``welfare``), and the
    price is Eq. 34 taken literally: p_u = U_N - U_{N \\ {u}}, with U_{N \\ {u}} the same sum
    without u. Since no UAV's choice depends on the others, this is exactly u's own value:
    a pay-as-bid rule, so shading bids pays off; and ignoring crowding makes the allocation
    suboptimal. Both failures are exhibited by ``GREEDY_COUNTEREXAMPLE``.
    """
    v = np.asarray(values, dtype=float)
    if v.ndim == 3:
        v = v[:, :, 0]
    if v.ndim != 2 or v.shape[1] == 0:
        raise ValueError(f"values must be (U, M) or (U, M, K) with M >= 1; got shape {v.shape}")
    assignment = np.argmax(v, axis=1)  # first maximum = lowest area index
    values_won = v[np.arange(v.shape[0]), assignment]
    total = values_won.sum()
    without = values_won.sum() - values_won  # U_{N \ {u}}: the others keep their choices
    return AuctionResult(
        assignment=assignment,
        prices=total - without,
        welfare=float(total),
        values_won=values_won,
        places=np.zeros(v.shape[0], dtype=int),
    )


# Three identical UAVs, two areas with three places each; the k-th UAV in an area adds
# little (area 0: 10, 4, 1; area 1: 8, 3, 1). The optimum spreads them: two in area 0 and
# one in area 1, welfare 10 + 4 + 8 = 22 (what vcg finds). paper_greedy reads only the
# first-place values, so all three crowd into area 0 (10 > 8): real welfare 10 + 4 + 1 = 15,
# while its own U_N claims 3 * 10 = 30. It is not truthful either: the price equals the bid,
# so UAV 0 reporting half its values still gets area 0 but pays 5 instead of 10.
GREEDY_COUNTEREXAMPLE: dict = {
    "values": np.array([[[10.0, 4.0, 1.0], [8.0, 3.0, 1.0]]] * 3),
    "capacity": 3,
    "optimal_welfare": 22.0,
    "greedy_welfare": 15.0,
}
GREEDY_COUNTEREXAMPLE["values"].setflags(write=False)
