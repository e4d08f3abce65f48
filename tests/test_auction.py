"""Alg. 1 estimation on a hand-computed case, place values, and trajectories in the env."""
import numpy as np
import pytest

from lain.assigners import auction_values, estimate, place_values, uav_task_rate
from lain.config import with_overrides
from lain.env import BatchedEnv


def _one_uav_two_tasks(remote_kappa=1e-28, deadlines=(10.5, 10.1)):
    a = lambda *v: np.array(v, float)
    return estimate(
        fly_dist_m=a(150.0).reshape(1, 1, 1), speed=15.0, p_fly_w=85.0, now_s=0.0,
        task_bits=a(1e6, 1e6).reshape(1, 1, 2), task_arrival_s=np.zeros((1, 1, 2)),
        task_deadline_s=a(*deadlines).reshape(1, 1, 2), task_weight=np.ones((1, 1, 2)),
        opt_rate_bps=a(1e8).reshape(1, 1, 1), opt_hz=a(3e9), opt_kappa=a(remote_kappa),
        opt_work_s=np.zeros((1, 1)), local_hz=2e9, local_kappa=1e-28,
        local_work_s=np.zeros((1, 1)), tx_power_w=0.5, cycles_per_bit=300.0)


def test_alg1_hand_case_local_cheapest():
    # T_fly = 150 / 15 = 10 s, E_fly = 85 W * 10 s = 850 J.
    # Local: 1e-28 * (2e9)^2 * 3e8 = 0.12 J, 0.15 s; TBS: 0.5 * 1e6 / 1e8 + 0.27 = 0.275 J.
    # Local is cheapest; both start at t = 10 s: 10.15 <= 10.5 succeeds, 10.15 > 10.1 fails.
    # E~ sums the chosen execution's energy over every task of the area (Alg. 1 line 18), the
    # one that misses its deadline included: 850 + 2 * 0.12.
    s, e = _one_uav_two_tasks()
    assert s[0, 0, 0] == 1.0
    assert e[0, 0, 0] == pytest.approx(850.0 + 2 * 0.12)


def test_alg1_hand_case_offload_cheapest():
    # With a free remote CPU (kappa 0) offloading costs 0.5 * 1e6 / 1e8 = 0.005 J < 0.12 J,
    # and takes 1e6 / 1e8 + 3e8 / 3e9 = 0.11 s: 10.11 <= 10.5 and 10.11 <= 10.12 both succeed.
    s, e = _one_uav_two_tasks(remote_kappa=0.0, deadlines=(10.5, 10.12))
    assert s[0, 0, 0] == 2.0
    assert e[0, 0, 0] == pytest.approx(850.0 + 2 * 0.005)


def test_place_values_marginal_tasks():
    # cap = stay * rate = 15 s * 10 tasks/s = 150 tasks: the 1st UAV takes the one success, the
    # 2nd adds none. Values = beta (g2 S - g1 E): 2 (1 - 0.001 * 850.24), 2 (0 - 0.001 * 850).
    s, e = _one_uav_two_tasks()
    v = place_values(s, e, 10.0, np.full((1, 1, 1), 850.0), np.full((1, 1, 1), 15.0), 2,
                     gamma1=1e-3, gamma2=1.0, beta=2.0)
    np.testing.assert_allclose(v[0, 0, 0], [2 * (1 - 0.85024), 2 * (0 - 0.85)])
    # Many successes: places split them in blocks of cap = 10 s * 10 tasks/s, non-increasing.
    v = place_values(np.full((1, 1, 1), 250.0), np.full((1, 1, 1), 900.0), 10.0,
                     np.full((1, 1, 1), 850.0), np.full((1, 1, 1), 10.0), 4, 0.0, 1.0, 1.0)
    np.testing.assert_allclose(v[0, 0, 0], [100, 100, 50, 0])


def test_uav_task_rate_by_hand(params):
    # Default: compute binds. Own 2 GHz + (2 x 3 + 4 GHz) / 6 UAVs = 3.667 GHz over
    # 0.75 Mbit x 300 cycles/bit = 0.225 Gcycles a task: 16.30 tasks/s < k_pull 30 per 1 s slot.
    assert uav_task_rate(params.scenario) == pytest.approx((2e9 + 10e9 / 6) / 2.25e8)
    # Two UAVs, k_pull 10: dispatch binds (10 per slot < (2 + 5) / 0.225 = 31.1).
    sc = with_overrides(params, {"scenario.n_uavs": 2, "scenario.k_pull": 10}).scenario
    assert uav_task_rate(sc) == pytest.approx(10.0)


@pytest.mark.parametrize("n_uavs", [4, 6])
def test_vcg_covers_every_area(params, n_uavs):
    """With at least as many UAVs as areas, the first UAV of an empty area is worth more than a
    second one anywhere: from slot 50 on (every UAV has arrived) no area is left empty."""
    from lain.calibrate import empty_share
    from lain.baselines import all_local
    from lain.env import run
    sc = with_overrides(params, {"scenario.n_uavs": n_uavs}).scenario
    env = BatchedEnv(sc, n_envs=4, seed=2000, assigner="vcg", ledger=True)
    run(env, all_local)
    assert empty_share(env) == 0.0
    ins = env.inside_counts()
    assert empty_share(env, from_slot=0) == pytest.approx((ins.n_inside == 0).mean())


def test_auction_values_shape_and_monotone(params):
    env = BatchedEnv(params.scenario, n_envs=3, seed=0, assigner="nearest")
    env.reset()
    v = auction_values(env.epoch_view())
    assert v.shape == (3, params.scenario.n_uavs, params.scenario.n_areas, params.scenario.n_uavs)
    assert (np.diff(v, axis=-1) <= 1e-12).all()


@pytest.mark.parametrize("assigner", ["vcg", "paper-greedy"])
def test_trajectory_straight_at_planned_speed_and_reaches_area(params, assigner):
    sc = with_overrides(params, {"scenario.epoch_slots": 100}).scenario   # one auction
    env = BatchedEnv(sc, n_envs=4, seed=2, assigner=assigner)
    step = env.reset()
    start, target = env.pos.copy(), env.target.copy()
    path = [start]
    for _ in range(sc.slots):
        step = env.step(np.zeros(step.active.shape, int))
        if step.done.any():
            break
        path.append(env.pos.copy())
    path = np.array(path)
    hop = np.linalg.norm(np.diff(path, axis=0), axis=-1)
    assert (hop <= sc.flight.v_max * sc.slot_s + 1e-9).all()            # at most v_max
    # straight line toward the area centre: every point on the segment start -> centre
    centre = env.world.area_xy[target]
    d = centre - start
    cross = d[..., 0] * (path[..., 1] - start[..., 1]) - d[..., 1] * (path[..., 0] - start[..., 0])
    assert np.abs(cross).max() <= 1e-6 * np.abs(d).max() ** 2 + 1e-6
    # reached: inside the assigned disc at the end, and stopped there
    r = env.world.area_r[target]
    assert (np.linalg.norm(path[-1] - centre, axis=-1) <= r).all()
    assert np.allclose(path[-1], path[-2])


def test_coverage_table_has_every_assigner_and_share(params):
    from lain.calibrate import COVERAGE_ASSIGNERS, coverage
    t = coverage(params, episodes=1, values=[4])
    assert list(t.assigner) == list(COVERAGE_ASSIGNERS) and (t.uavs == 4).all()
    assert t[["lb-rbo offloader", "mu-so offloader", "empty from slot 50"]].apply(
        lambda c: c.between(0, 1)).all().all()
