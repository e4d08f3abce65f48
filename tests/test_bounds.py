"""The upper bound (lain.bounds): hand-checked optima, and bound >= every policy on random
small episodes."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from lain.baselines import naive_earliest_finish
from lain.bounds import (completion_lp, episode_bounds, evaluate_with_bound,
                         fifo_dispatch_slots, station_se_max)
from lain.config import with_overrides
from lain.env import BatchedEnv, run
from lain.methods import METHODS, make_method

NO_CHECKPOINT = [m for m, spec in METHODS.items() if not spec.needs_checkpoint and m != "bound"]


# --- the LP core on hand-made arrays --------------------------------------------------------
def test_windows_by_hand():
    # One node, 1 s per task. A in [0, 1], C in [1, 2], B in [0, 2]: only two fit.
    b = completion_lp(release_s=[0, 0, 1], deadline_s=[1, 2, 2], cycles=[1, 1, 1], node_hz=[1.0],
                      size_bits=[1, 5, 1])
    assert b.tasks == pytest.approx(2.0)
    assert b.bits == pytest.approx(6.0)             # B (5 bit) and one of A, C


def test_long_window_binds():
    # Each of [0, 2] and [2, 4] holds one task fully, but a task straddling them (r = 1,
    # D = 3) is only counted by the window [0, 4]: 4 tasks of 1 s each need exactly 4 s.
    b = completion_lp([0, 2, 1, 0], [2, 4, 3, 4], [1, 1, 1, 1.5], [1.0])
    assert b.tasks == pytest.approx(1 + 1 + 1 + 1 / 1.5)     # 4 s of capacity, the last 1.5 s


def test_identical_nodes_pool_and_a_task_never_splits_across_them():
    # Two identical 1 Hz nodes, window [0, 1]: three 1 s tasks -> 2.
    assert completion_lp([0] * 3, [1] * 3, [1] * 3, [1.0, 1.0]).tasks == pytest.approx(2.0)
    # A 2 s task due in 1 s cannot succeed, even though two nodes have 2 s between them.
    assert completion_lp([0], [1], [2], [1.0, 1.0]).tasks == pytest.approx(0.0)
    # Mixed speeds: 1 Hz and 3 Hz nodes, 1 cycle tasks in [0, 1]: 1 + 3 = 4 of 6.
    assert completion_lp([0] * 6, [1] * 6, [1] * 6, [1.0, 3.0]).tasks == pytest.approx(4.0)


def test_dispatch_capacity_binds_in_pull_any():
    # 10 tasks at slot 0, due at 2 s, nodes fast: 2 dispatches per slot -> 4.
    n = 10
    b = completion_lp(np.zeros(n), np.full(n, 2.0), np.full(n, 1e-3), [1.0], area=np.zeros(n, int),
                      capacity=np.full((5, 1), 2), slot_s=1.0)
    assert b.tasks == pytest.approx(4.0)
    # Capacity only at slot 1: still 2 (and these start no earlier than t = 1).
    cap = np.array([[0], [2], [0], [0]])
    b = completion_lp(np.zeros(3), [2.0, 2.0, 1.0], [0.6] * 3, [1.0], area=np.zeros(3, int),
                      capacity=cap, slot_s=1.0)
    assert b.tasks == pytest.approx(1 / 0.6)      # only [1, 2] is usable, 0.6 s each


def test_upload_moves_the_compute_deadline_by_hand():
    # One 1 Hz node, tasks of 0.3 cycles released at 0 and due at 2 s; half of them also have a
    # task due at 1 s beside them (a breakpoint at 1 s). Without upload terms 2 / 0.3 tasks fit.
    # With a 1 s upload each must be computed by 1 s: 1 / 0.3 (the breakpoint is exact).
    n = 10
    r, dl = np.zeros(n + 1), np.r_[np.full(n, 2.0), 1.0]
    cyc = np.r_[np.full(n, 0.3), 0.3]
    up = np.r_[np.full(n, 1.0), 0.0][:, None]
    assert completion_lp(r, dl, cyc, [1.0]).tasks == pytest.approx(2 / 0.3)
    assert completion_lp(r, dl, cyc, [1.0], upload_s=up).tasks == pytest.approx(1 / 0.3)
    # A compute deadline between breakpoints is rounded up to the next one (a relaxation):
    # with a 0.4 s upload the tasks due at 2 s may still use all of [1, 2).
    up4 = np.r_[np.full(n, 0.4), 0.0][:, None]
    assert completion_lp(r, dl, cyc, [1.0], upload_s=up4).tasks == pytest.approx(2 / 0.3)
    # Uploads do not occupy the node (Eq. 20): a fast node takes all ten despite 0.1 s uploads.
    b = completion_lp(np.zeros(n), np.ones(n), np.ones(n), [1e12], upload_s=np.full((n, 1), 0.1))
    assert b.tasks == pytest.approx(10.0)
    # An upload longer than the window: the task cannot succeed there.
    assert completion_lp([0.0], [1.0], [0.3], [1.0], upload_s=[[0.8]]).tasks == 0.0


def test_station_channel_bound_holds_for_every_inside_uav(params):
    sc = with_overrides(params, {"scenario.slots": 30, "scenario.epoch_slots": 10}).scenario
    env = BatchedEnv(sc, n_envs=3, seed=8)
    se_max = station_se_max(sc, env.world)                       # (M, B + 1)
    step = env.reset()
    U, seen = sc.n_uavs, 0
    for _ in range(sc.slots):
        inside = env.inside()
        got = env._se[..., U:]                                    # (E, U, B + 1) this slot
        assert (got[inside] <= se_max[env.target[inside]] * (1 + 1e-12)).all()
        seen += inside.sum()
        step = env.step(np.zeros(step.active.shape, np.int64))
    assert seen > 50


def test_fifo_replay_by_hand():
    # Area 0: capacity 2 at slots 0 and 2; the third task expires (due 1 s) before slot 2.
    s = fifo_dispatch_slots(arrival_slot=[0, 0, 0, 1], deadline_s=[1, 3, 1, 4], area=[0] * 4,
                            capacity=np.array([[1], [0], [2]]), slot_s=1.0)
    np.testing.assert_array_equal(s, [0, 2, -1, 2])


# --- hand-made episodes in the env ------------------------------------------------------------
def one_uav_slow_stations(params, **o):
    """One UAV always inside one area covering the region; the TBSs and the ABS so slow that no
    task fits there; ten 0.25 s tasks (d c = 5e8 cycles at 2 GHz) at t = 0, due at 2 s."""
    return with_overrides(params, {
        "scenario.slots": 6, "scenario.epoch_slots": 3, "scenario.n_uavs": 1,
        "scenario.k_pull": 10, "scenario.cpu.tbs_hz": 1e6, "scenario.cpu.abs_hz": 1e6,
        "scenario.task.size_mean_mbit": 5e8 / 300 / 1e6, "scenario.task.size_rel_halfwidth": 0.0,
        "scenario.task.deadline_slots_min": 2, "scenario.task.deadline_slots_max": 2,
        "scenario.areas": [dict(x=500.0, y=500.0, radius=800.0, backlog=10, arrival_rate=0.0)],
        **o})


def run_method(params, method, n_envs, seed, offloader=None):
    assigner, off = make_method(method, params, seed) if offloader is None else ("vcg", offloader)
    env = BatchedEnv(params.scenario, n_envs=n_envs, seed=seed, assigner=assigner, ledger=True)
    run(env, off)
    return env


@pytest.mark.parametrize("pull", ["fifo", "any"])
def test_hand_made_episode_bound_is_the_optimum(params, pull):
    p = one_uav_slow_stations(params)
    # Local CPU: 2 s / 0.25 s = 8 tasks by the deadline; nothing else can run them.
    for method in ("all-local", "coord-greedy"):
        b = episode_bounds(run_method(p, method, 1, 0), pull)
        assert b.bound_tasks.iloc[0] == pytest.approx(8.0)
        assert b.n_succeeded.iloc[0] == 8 and b.gap.iloc[0] == pytest.approx(0.0)
        assert b.bound_bits.iloc[0] == pytest.approx(8 * 5e8 / 300)


def test_hand_made_episode_dispatch_capacity(params):
    # k_pull 2: 2 tasks per slot at slots 0 and 1 are the only ones that can be dispatched in
    # time (due at 2 s) -> 4, all of them doable locally (0.25 s each).
    p = one_uav_slow_stations(params, **{"scenario.k_pull": 2})
    for pull in ("fifo", "any"):
        b = episode_bounds(run_method(p, "all-local", 1, 0), pull)
        assert b.bound_tasks.iloc[0] == pytest.approx(4.0) and b.n_succeeded.iloc[0] == 4


# --- bound >= every policy on random small episodes ------------------------------------------
@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 10_000), n_uavs=st.integers(1, 3), k_pull=st.integers(1, 4),
       size=st.sampled_from([0.75, 3.0, 8.0, 12.0]), bandwidth=st.sampled_from([2e6, 1e7]),
       dmax=st.integers(1, 3), rate=st.floats(1.0, 6.0))
def test_bound_dominates_every_policy(params, seed, n_uavs, k_pull, size, bandwidth, dmax, rate):
    # Two large areas (UAVs get inside within the few slots), tasks up to 12 Mbit: the
    # dispatch capacity, the deadlines or the CPUs bind, depending on the draw. obs-rule and
    # random-mix choose their weights and p on 2 validation episodes (not 16): whatever they
    # choose, they are policies that the bound must dominate, and the search was most of the
    # test's time.
    p = with_overrides(params, {
        "evaluation.episodes": 2,
        "scenario.slots": 8, "scenario.epoch_slots": 4, "scenario.n_uavs": n_uavs,
        "scenario.k_pull": k_pull, "scenario.task.size_mean_mbit": size,
        "scenario.channel.bandwidth_hz": bandwidth, "scenario.task.deadline_slots_max": dmax,
        "scenario.areas": [dict(x=300.0, y=300.0, radius=350.0, backlog=4, arrival_rate=rate),
                           dict(x=700.0, y=700.0, radius=350.0, backlog=4, arrival_rate=rate)]})
    methods = {m: None for m in NO_CHECKPOINT} | {"naive": naive_earliest_finish}
    for name, off in methods.items():
        env = run_method(p, name, 2, seed, off)
        bounds = {(pull, bw): episode_bounds(env, pull, bw)     # each LP solved once
                  for pull in ("fifo", "any") for bw in (False, True)}
        for (pull, bw), b in bounds.items():
            assert (b.bound_tasks >= b.n_succeeded - 1e-6).all(), (name, pull, bw, b)
            assert (b.bound_bits >= b.bits_succeeded * (1 - 1e-9) - 1e-3).all(), (name, pull, bw)
            assert (b.n_succeeded == b.n_succeeded_ledger).all()
        # Fifo is one feasible pull of the "any" relaxation.
        assert (bounds["any", False].bound_tasks
                >= bounds["fifo", False].bound_tasks - 1e-6).all()


def test_bound_dominates_a_learned_policy(params, tmp_path):
    pytest.importorskip("torch")
    from lain.marl import load_policy, train
    p = with_overrides(params, {
        "scenario.slots": 6, "scenario.epoch_slots": 3, "scenario.n_uavs": 2,
        "scenario.k_pull": 3, "scenario.task.size_mean_mbit": 3.0,
        "training.n_envs": 2, "training.total_env_steps": 24, "training.hidden": 16,
        "training.latent_dim": 8, "training.minibatch_size": 8, "training.ppo_epochs": 1})
    train("happo", p, 0, tmp_path, progress=False)
    env = run_method(p, "happo", 2, 5, load_policy(tmp_path / "checkpoint.pt"))
    for bw in (False, True):
        b = episode_bounds(env, bandwidth=bw)
        assert (b.bound_tasks >= b.n_succeeded - 1e-6).all()


def test_evaluate_with_bound_columns(params):
    p = with_overrides(params, {"scenario.slots": 6, "scenario.epoch_slots": 3,
                                "scenario.k_pull": 4})
    df = evaluate_with_bound("vcg+lb-rbo", p, episodes=2, seed=3)
    assert len(df) == 2
    for c in ("completion_ratio", "bound_tasks", "bound_bits", "bound_completion_ratio", "gap"):
        assert df[c].notna().all()
    assert (df.gap >= -1e-9).all() and (df.gap <= 1).all()
    np.testing.assert_allclose(df.gap, (df.bound_tasks - df.n_succeeded) / df.bound_tasks)
    assert (df.bound_completion_ratio >= df.completion_ratio - 1e-9).all()
    assert "lp_seconds" not in df              # results are the same bytes on every run


def test_bound_dominates_the_exhaustive_optimum(params):
    """Every action sequence of a tiny episode (1 UAV, 2 tasks per slot, 3 slots, 4
    destinations: up to 16^3 runs): the best one is still <= the bound."""
    import copy
    import itertools
    p = with_overrides(params, {
        "scenario.slots": 3, "scenario.epoch_slots": 3, "scenario.n_uavs": 1,
        "scenario.k_pull": 2, "scenario.task.size_mean_mbit": 10.0,
        "scenario.task.deadline_slots_max": 2,
        "scenario.areas": [dict(x=500.0, y=500.0, radius=800.0, backlog=6, arrival_rate=0.0)]})
    env = BatchedEnv(p.scenario, n_envs=1, seed=2, assigner="nearest", ledger=True)
    step = env.reset()
    root = copy.deepcopy(env)
    for _ in range(p.scenario.slots):                  # all local ("nearest": same UAV path)
        env.step(np.zeros(step.active.shape, np.int64))
    bound = episode_bounds(env).bound_tasks.iloc[0]
    bound_bw = episode_bounds(env, bandwidth=True).bound_tasks.iloc[0]
    acts = [np.array(a).reshape(1, 1, 2) for a in itertools.product(range(env.n_dest), repeat=2)]
    best = 0

    def search(env, step, depth):
        nonlocal best
        seen = set()
        for a in acts:
            a = np.where(step.active, a, 0)
            if a.tobytes() in seen:
                continue
            seen.add(a.tobytes())
            e = copy.deepcopy(env)
            s = e.step(a)
            if depth == e.scenario.slots - 1:
                best = max(best, int(e.metrics().n_succeeded.iloc[0]))
            else:
                search(e, s, depth + 1)
    search(root, step, 0)
    assert 0 < best <= bound_bw + 1e-9 and bound_bw <= bound + 1e-9   # (seed 2: 4, 4.0, 4.0)
    assert bound < 6                     # the CPUs bind: not every backlog task can succeed
