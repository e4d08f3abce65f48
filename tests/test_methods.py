"""The method registry, your own policy through evaluate(), and the one masked-action rule."""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from lain import method_info, methods
from lain.baselines import all_local
from lain.config import with_overrides
from lain.env import BatchedEnv, run
from lain.evaluate import evaluate
from lain.methods import Method, figure_methods, get, make_method, names, register

ROOT = Path(__file__).resolve().parents[1]
SMALL = {"scenario.slots": 12, "scenario.epoch_slots": 6, "scenario.k_pull": 6}
METRICS = ["completion_ratio", "avg_latency_s", "energy_efficiency_bit_per_j", "episode_reward"]


def test_registry_is_complete_and_styled():
    assert set(names("learned")) == {"happo", "dhappo", "happo-derived", "dhappo-derived"}
    assert {"happo", "dhappo"} <= set(figure_methods())           # the derived ones are not
    assert not {"happo-derived", "dhappo-derived"} & set(figure_methods())
    assert {"gm-sp", "mu-so", "lb-rbo"} <= set(names("baseline"))
    for name in figure_methods():
        m = get(name)
        assert m.label and m.color and m.linestyle
    assert [m for m in names() if get(m).needs_checkpoint] == ["dhappo", "happo",
                                                                "dhappo-derived", "happo-derived"]
    with pytest.raises(ValueError, match="allowed: .*lb-rbo"):
        get("nope")
    with pytest.raises(ValueError, match="reference line"):
        make_method("bound", None)


def test_a_callable_is_evaluated_on_the_same_episodes_as_a_name(params):
    p = with_overrides(params, SMALL)
    mine = evaluate(lambda env, step: np.zeros(step.active.shape, np.int64), p, episodes=3,
                    seed=7)
    named = evaluate("all-local", p, episodes=3, seed=7)           # vcg + all local
    pd.testing.assert_frame_equal(mine[METRICS], named[METRICS])
    assert set(mine.method) == {"<lambda>"}
    # an explicit assigner: GM-SP is the nearest area + all local
    gm = evaluate(all_local, p, episodes=3, seed=7, assigner="gm-sp")
    pd.testing.assert_frame_equal(gm[METRICS], evaluate("gm-sp", p, episodes=3, seed=7)[METRICS])


def test_run_twice_plays_the_same_episodes(params):
    env = BatchedEnv(with_overrides(params, SMALL).scenario, n_envs=2, seed=3)
    a = run(env, all_local)
    b = run(env, all_local)
    pd.testing.assert_frame_equal(a, b)
    assert len(a) == 2 and (a.episode == 0).all()
    c = run(env, all_local, episode=1)
    assert (c.episode == 1).all() and not c.n_tasks.equals(a.n_tasks)


def test_one_registration_adds_a_method_to_the_figures(params):
    def everything_to_the_abs(env, step):
        return np.where(step.active, env.n_dest - 1, 0)
    try:
        register(Method("my-abs", "baseline", "all to the ABS (mine)", "teal", "*", "-", "vcg",
                        lambda params, seed: everything_to_the_abs, in_figures=True))
        assert figure_methods()[-1] == "my-abs"
        assert method_info.figure_methods()[-1] == "my-abs"      # what the figures read
        df = evaluate("my-abs", with_overrides(params, SMALL), episodes=2, seed=1)
        assert set(df.method) == {"my-abs"}
        from lain import plots
        assert plots.style("my-abs") == ("teal", "*", "all to the ABS (mine)", "-")
    finally:
        methods.METHODS.pop("my-abs", None)


def test_the_registry_is_one_and_every_made_method_has_its_factory():
    assert methods.METHODS is method_info.METHODS
    made = {n for n in names() if get(n).offloader is not None}
    assert made == set(methods.FACTORIES) >= set(names(*method_info.MADE))
    with pytest.raises(ValueError, match="needs an offloader factory"):
        register(Method("no-factory", "baseline", "x", "k", "o", "-"))
    with pytest.raises(ValueError, match="kind: must be one of"):
        register(Method("no-kind", "other", "x", "k", "o", "-"))
    assert "no-factory" not in names() and "no-kind" not in names()


def test_the_method_metadata_loads_no_offloader():
    """What the figures and the report read of the methods (names, kinds, looks) imports none of
    the simulator: lain.methods attaches the factories."""
    code = ("import sys, lain.method_info, lain.plots, lain.results, lain.readme; "
            "assert lain.method_info.figure_methods(); "
            "bad = [m for m in sys.modules if m in ('lain.env', 'lain.baselines', 'lain.obs_rule', "
            "'lain.decisions', 'lain.decision_kernels', 'lain.bounds', 'lain.evaluate', "
            "'lain.methods') or m.startswith('lain.marl')]; assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_the_trained_learners_are_the_ones_lain_marl_trains():
    from lain.marl.train import METHODS
    from lain.results import TRAINED
    assert TRAINED == METHODS


def test_masked_choice_raises_naming_where(params):
    sc = with_overrides(params, SMALL).scenario
    env = BatchedEnv(sc, n_envs=2, seed=0, assigner="nearest")
    step = env.reset()
    while not step.active.any():
        step = env.step(np.zeros(step.active.shape, np.int64))
    e, u, j = np.argwhere(step.active)[0]
    a = np.zeros(step.active.shape, np.int64)
    masked = np.flatnonzero(~step.action_mask[e, u, j])
    if masked.size == 0:                                  # every UAV in range: mask an empty slot
        pytest.skip("no masked destination for a real task in this draw")
    a[e, u, j] = masked[0]
    with pytest.raises(ValueError, match=f"env {e}, UAV {u}, task slot {j}.*allowed"):
        env.step(a)


def test_pettingzoo_and_batched_env_share_the_masked_rule(params):
    from lain.pz import parallel_env
    over = {"scenario__slots": 12, "scenario__epoch_slots": 6, "scenario__k_pull": 6,
            "scenario__uav_range_m": 50.0}
    pz = parallel_env(seed=4, **over)
    pz.reset(seed=4)
    sc = pz.scenario
    env = BatchedEnv(sc, n_envs=1, seed=4, masked="local")
    step = env.reset()
    rng = np.random.default_rng(0)
    for _ in range(sc.slots - 1):
        a = rng.integers(0, env.n_dest, step.active.shape)        # ignores the mask
        _, rew, _, _, infos = pz.step({ag: a[0, u] for u, ag in enumerate(pz.possible_agents)})
        step = env.step(a)
        np.testing.assert_allclose([rew[ag] for ag in pz.possible_agents], step.reward[0])
        assert [infos[ag]["masked_replaced"] for ag in pz.possible_agents] == \
            list(env.masked_replaced[0])
    assert env.masked_replaced.sum() >= 0
