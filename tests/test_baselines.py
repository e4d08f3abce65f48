"""The baselines' rules and the waiting tasks they read (queued_tasks, the observation's count)."""
import numpy as np
import pytest

from lain.baselines import RandomMix, best_mix_p
from lain.methods import make_method
from lain.config import with_overrides
from lain.env import BatchedEnv
from lain.evaluate import run


def waiting_by_hand(env):
    """(E, M) lists of the valid waiting task indices: arrived by now, not pulled (at or past
    the head), deadline still ahead; in arrival order."""
    tk, t0 = env.tasks, env.t * env.scenario.slot_s
    out = np.empty((env.n_envs, env.n_areas), object)
    for e in range(env.n_envs):
        for m in range(env.n_areas):
            hi = tk.first_idx[e, m, env.t + 1]
            out[e, m] = [i for i in range(env.head[e, m], hi) if tk.deadline_s[e, m, i] > t0]
    return out


def test_queued_tasks_and_the_observed_count_are_the_valid_waiting_tasks(params):
    """On default episodes under LB-RBO (whose queues grow where no UAV is inside, with expired
    tasks among the waiting ones): queued_tasks returns every valid waiting task, oldest first,
    and the observation's and the state's area counts are their number."""
    assigner, off = make_method("lb-rbo", params)
    env = BatchedEnv(params.scenario, n_envs=4, seed=1000, assigner=assigner)
    step = env.reset()
    K, M, U = env.k_pull, env.n_areas, env.n_agents
    long_queue = False
    for _ in range(params.scenario.slots - 1):
        step = env.step(off(env, step))
        ref = waiting_by_hand(env)
        bits, arr, dl, w = env.queued_tasks()
        counts = np.vectorize(len)(ref)
        spans = [r[-1] - r[0] + 1 for r in ref.ravel() if r]
        long_queue |= max(spans, default=0) > 2 * K     # the old window of 2 k_pull positions
        np.testing.assert_array_equal(w.sum(axis=2), counts)
        for e in range(env.n_envs):
            for m in range(M):
                n = counts[e, m]
                np.testing.assert_array_equal(bits[e, m, :n], env.tasks.size_bits[e, m, ref[e, m]])
                np.testing.assert_array_equal(dl[e, m, :n], env.tasks.deadline_s[e, m, ref[e, m]])
        obs_count = step.obs[:, :, env.obs_layout["area_waiting"]][..., 0] * K
        np.testing.assert_allclose(obs_count, np.take_along_axis(counts, env.target, 1),
                                   atol=1e-4)
        assert env.state_layout["area_waiting"].start == U * env.obs_dim + env.n_nodes
        state_count = step.state[:, env.state_layout["area_waiting"]] * K
        np.testing.assert_allclose(state_count, counts, atol=1e-4)
    assert long_queue                                    # ... cut valid tasks off here
    b4 = env.queued_tasks(max_n=3)[0]
    np.testing.assert_array_equal(b4, env.queued_tasks()[0][:, :, :3])


@pytest.mark.parametrize("mean", [0.3, 1.1])
def test_mu_so_threshold_is_the_scenario_mean_size(params, mean):
    p = with_overrides(params, {"scenario.task.size_mean_mbit": mean})
    _, off = make_method("mu-so", p)
    assert off.size_threshold_bits == pytest.approx(mean * 1e6)
    env = BatchedEnv(p.scenario, n_envs=2, seed=3, assigner="mu-so")
    step = env.reset()
    n_big = n_small = 0
    for _ in range(p.scenario.slots):
        a = off(env, step)
        big = env.slot_view().bits > mean * 1e6
        assert (a[big] > 0).all() and (a[step.active & ~big] == 0).all()
        n_big, n_small = n_big + big.sum(), n_small + (step.active & ~big).sum()
        step = env.step(a)
    assert n_big > 0 and n_small > 0                    # both kinds at every size of the sweep


def test_random_mix_extremes_and_allowed_actions(params):
    env = BatchedEnv(params.scenario, n_envs=3, seed=2)
    step = env.reset()
    for _ in range(5):
        assert (RandomMix(1.0)(env, step) == 0).all()
        a = RandomMix(0.0, seed=1)(env, step)
        assert (a[step.active] > 0).all() and (a[~step.active] == 0).all()
        assert np.take_along_axis(step.action_mask, a[..., None], -1).all()
        half = RandomMix(0.5, seed=2)(env, step)[step.active]
        assert 0.35 < (half == 0).mean() < 0.65
        step = env.step(a)


def test_random_mix_p_is_chosen_on_validation_episodes(params):
    small = {"scenario.slots": 10, "scenario.epoch_slots": 5,
             "baselines.random_mix.p_local": [0.0, 0.5, 1.0]}
    p, table = best_mix_p(with_overrides(params, small), episodes=2)
    assert list(table.p_local) == [0.0, 0.5, 1.0] and p in (0.0, 0.5, 1.0)
    assert table.completion_ratio[table.p_local == p].item() == table.completion_ratio.max()
    # The test seed plays no part in the choice.
    other = with_overrides(params, {**small, "evaluation.seed": 7})
    assert best_mix_p(other, episodes=2)[1].equals(table)
    # The choice is what random-mix then plays.
    env = BatchedEnv(with_overrides(params, small).scenario, n_envs=2, seed=5)
    _, off = make_method("random-mix", with_overrides(params, small))
    assert isinstance(off, RandomMix) and off.p_local == p
    run(env, off)


def test_calibration_targets_judged_by_hand():
    import pandas as pd

    from lain.calibrate import BOUND, targets
    c = {"all-local": 0.50, "all-tbs": 0.30, "all-abs": 0.20, "random": 0.70,
         "random-mix (p = 0.45)": 0.72, "gm-sp": 0.5, "mu-so": 0.6, "lb-rbo": 0.80,
         "vcg+lb-rbo": 0.79, "coord-greedy": 0.85, BOUND: 0.84}
    t = pd.DataFrame({"completion_ratio": c, "avg_latency_s": {k: 1.0 for k in c},
                      "energy_efficiency_bit_per_j": {k: 1.0 for k in c}})
    t.loc["mu-so", "avg_latency_s"] = 3.5                         # one baseline too slow
    g = targets(t).set_index("target")
    assert g.value.iloc[0] == pytest.approx(0.30)             # 0.50 - 0.20
    assert g.loc["no fixed destination within 5% of the best heuristic", "value"] == \
        pytest.approx(0.95 * 0.80 - 0.50)
    greedy = "coord-greedy >= 7 points above the best random mixture"
    bound = "upper bound >= 10 points above the best random mixture"
    assert g.loc[greedy, "value"] == pytest.approx(0.13) and g.loc[greedy, "holds"]
    assert g.loc[bound, "value"] == pytest.approx(0.12) and g.loc[bound, "holds"]
    assert g.loc["best rule-based baseline completes >= 60%", "holds"]      # 0.80
    assert not g.loc["every baseline's latency in 0.5-3 s", "holds"]        # MU-SO's 3.5 s
    t.loc["coord-greedy", "completion_ratio"] = 0.75             # only 3 points of head-room
    assert not targets(t).set_index("target").loc[greedy, "holds"]
