"""coord-greedy (lain.baselines.coord_greedy): deterministic, vectorised, and its counting of the
slot's earlier choices is the env's own arithmetic (what it offloads succeeds)."""
import numpy as np
import pandas as pd
from hypothesis import given, settings, strategies as st

from lain.baselines import coord_greedy, naive_earliest_finish
from lain.methods import METHODS, make_method
from lain.config import with_overrides
from lain.env import BatchedEnv
from lain.evaluate import run


def small(params, **o):
    return with_overrides(params, {"scenario.slots": 10, "scenario.epoch_slots": 5,
                                   "scenario.k_pull": 8, **o}).scenario


def test_registered_as_a_vcg_method(params):
    assert "coord-greedy" in METHODS
    assert make_method("coord-greedy", params) == ("vcg", coord_greedy)


def test_per_slot_decisions_are_deterministic_and_pure(params):
    sc = small(params)
    a, b = (BatchedEnv(sc, n_envs=3, seed=21, ledger=True) for _ in range(2))
    sa, sb = a.reset(), b.reset()
    for _ in range(sc.slots):
        act = coord_greedy(a, sa)
        np.testing.assert_array_equal(act, coord_greedy(a, sa))      # no hidden state
        np.testing.assert_array_equal(act, coord_greedy(b, sb))      # same episode, same acts
        assert np.take_along_axis(sa.action_mask, act[..., None], -1).all()
        sa, sb = a.step(act), b.step(coord_greedy(b, sb))
    pd.testing.assert_frame_equal(a.ledger(), b.ledger())


def test_vectorised_across_envs_equals_one_env_at_a_time(params):
    sc = small(params)
    batch = BatchedEnv(sc, n_envs=3, seed=4, ledger=True)
    run(batch, coord_greedy)
    one = BatchedEnv(sc, n_envs=1, seed=4, ledger=True)
    run(one, coord_greedy)
    lb = batch.ledger()
    pd.testing.assert_frame_equal(one.ledger(), lb[lb.env == 0].reset_index(drop=True))


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000), n_uavs=st.integers(1, 6), k_pull=st.integers(1, 12),
       bandwidth=st.sampled_from([2e6, 1e7, 1.8e7]), size=st.sampled_from([0.3, 0.75, 1.1]))
def test_what_it_admits_the_env_admits(params, seed, n_uavs, k_pull, bandwidth, size):
    """Counting the slot's earlier choices (busy time, bandwidth shares) exactly: no task it
    offloads turns out late or rejected; the only late tasks are the doomed ones it keeps
    local."""
    sc = small(params, **{"scenario.n_uavs": n_uavs, "scenario.k_pull": k_pull,
                          "scenario.channel.bandwidth_hz": bandwidth,
                          "scenario.task.size_mean_mbit": size})
    env = BatchedEnv(sc, n_envs=2, seed=seed, ledger=True)
    run(env, coord_greedy)
    led = env.ledger()
    late = led[led.status == "late"]
    assert (late.destination == late.dispatcher).all()
    assert not (led.status == "rejected").any()


def test_naive_herds_and_coord_greedy_does_not(params):
    sc = with_overrides(params, {"scenario.slots": 10, "scenario.epoch_slots": 5}).scenario
    out = {}
    for name, off in (("coord", coord_greedy), ("naive", naive_earliest_finish)):
        env = BatchedEnv(sc, n_envs=2, seed=1000, ledger=True)
        run(env, off)
        led = env.ledger()
        late = led[led.status.isin(["late", "rejected"])]
        out[name] = ((late.destination != late.dispatcher).sum(),
                     (led.status == "succeeded").sum())
    assert out["coord"][0] == 0 and out["naive"][0] > 0
    assert out["coord"][1] > out["naive"][1]
