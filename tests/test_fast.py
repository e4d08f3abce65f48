"""The compiled acting (lain.marl.speed.compiled_acting) against the reference path
(lain.decisions' SlotDecisions with the torch actors): the same observations, states, masks and draws bit for
bit, the same actions, and logits equal up to float32 rounding."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from lain.config import load_params, with_overrides
from lain.decisions import SlotDecisions
from lain.marl.acting import Acting, decide_tasks
from lain.marl.actors import ACTIVATIONS
from lain.marl.speed.compiled_acting import (GEMM_ROWS, NONE, _activate, _dense, _tanh,
                                             pack_actors, slot_draws)
from lain.marl.train import Runner

SMALL = {"scenario.n_uavs": 4, "scenario.slots": 12, "scenario.epoch_slots": 6,
         "scenario.k_pull": 8, "training.n_envs": 2, "training.hidden": 32,
         "training.latent_dim": 8}


@pytest.fixture(scope="module")
def params():
    return load_params("params.yaml")


def rollout(params, method, observation, fast, seed=3):
    p = with_overrides(params, {**SMALL, "training.observation": observation})
    runner = Runner(method, p, seed)
    runner.algo.fast_acting = fast
    return runner.collect()[0]


@pytest.mark.parametrize("observation", ["derived", "paper"])
@pytest.mark.parametrize("method", ["happo", "dhappo"])
def test_a_rollout_is_the_reference_rollout(params, method, observation):
    """One update's rollout, fast and reference, from the same seed: every stored array equal
    (the observation and the critic's state bit for bit, the sampled actions identical)."""
    ref, fast = (rollout(params, method, observation, f) for f in (False, True))
    assert ref.active.any()
    for name in ("obs", "state", "allowed", "active", "actions", "noise", "rewards", "dones",
                 "slot_end", "values"):
        a, b = getattr(ref, name), getattr(fast, name)
        assert a.shape == b.shape, name
        assert torch.equal(a, b), name


@pytest.mark.parametrize("method", ["happo", "dhappo"])
def test_deterministic_acting_is_the_reference_acting(params, method):
    """Validation and evaluation play the argmax (z_K = 0): the fast and the reference path
    decide the same slots, with trained-looking weights (scaled up so that logits differ)."""
    p = with_overrides(params, {**SMALL, "training.observation": "paper"})
    runner = Runner(method, p, 0)
    with torch.no_grad():
        for a in runner.algo.actors:
            a.obs_head.out.weight.mul_(300.0)           # HARL's 0.01 gain: near-uniform at init
    env = runner.make_env(0)
    env.reset()
    for _ in range(p.scenario.slots):
        outs = [decide_tasks(Acting(runner.algo.actors, fast), "paper", env, None, True)
                for fast in (False, True)]
        np.testing.assert_array_equal(outs[0].slot, outs[1].slot)
        np.testing.assert_array_equal(outs[0].obs, outs[1].obs)
        env.step(outs[1].slot)


@pytest.mark.parametrize("activation", list(ACTIVATIONS))
@pytest.mark.parametrize("method", ["happo", "dhappo"])
def test_logits_match_the_torch_actors(params, method, activation):
    """The packed actors' logits (every agent, six rows at once: four through the transposed
    weights, two by gemv) against each torch actor on its own: equal up to float32 rounding
    (here 2e-5 of the logits' scale)."""
    p = with_overrides(params, {**SMALL, "training.activation": activation,
                                "training.observation": "derived", "training.n_envs": 6})
    runner = Runner(method, p, 1)
    with torch.no_grad():
        for a in runner.algo.actors:
            a.obs_head.out.weight.mul_(100.0)
    env = runner.make_env(0)
    env.reset()
    d = SlotDecisions(env)
    noise, uniform = slot_draws(torch.Generator().manual_seed(0), d.n_substeps, d.E, d.U,
                                runner.algo.noise_dim, False)
    fast = decide_tasks(Acting(runner.algo.actors, True), "derived", env, None, True)
    obs = torch.from_numpy(fast.obs[0])
    z = torch.zeros(d.E, runner.algo.noise_dim)
    with torch.no_grad():
        want = np.stack([a(obs[:, u], z).logits[..., 0].numpy()
                         for u, a in enumerate(runner.algo.actors)], 1)            # (E, U, D)
    from lain.marl.speed.compiled_acting import _logits, _scratch
    packed = pack_actors(runner.algo.actors)
    D, F = d.D, (obs.shape[-1] - 3 - 3 - d.U) // d.D
    got = np.empty_like(want)
    for u in range(d.U):
        head = runner.algo.actors[0].obs_head        # its rows: F features, then the task's
        scratch = _scratch(d.E, obs.shape[-1], p.training.hidden, runner.algo.noise_dim,
                           head.WIDTH, D, F + len(head.task))
        scratch[0][:] = fast.obs[0][:, u]
        scratch[7][:] = 0.0
        logits = np.empty((d.E, D), np.float32)
        _logits(d.E, packed, u, D, F, scratch, logits)
        got[:, u] = logits
    scale = np.abs(want).max()
    assert scale > 0.1
    np.testing.assert_allclose(got, want, atol=2e-5 * scale, rtol=0)


@pytest.mark.parametrize("rows", [1, 3, 4, 7, GEMM_ROWS, GEMM_ROWS + 1, 40])
@pytest.mark.parametrize("transposed", [False, True])
def test_dense_is_x_times_w_plus_b_by_row_and_by_block(rows, transposed):
    """A gemv per row, four rows at a time through w.T (when given), one gemm above
    GEMM_ROWS: the same product every way."""
    rng = np.random.default_rng(rows)
    x, w, b = (rng.standard_normal(s).astype(np.float32) for s in ((rows, 37), (37, 20), 20))
    wt = np.ascontiguousarray(w.T) if transposed else NONE
    out = np.full((rows, 20), np.nan, np.float32)
    _dense(x, w, wt, b, out)
    np.testing.assert_allclose(out, x.astype(np.float64) @ w + b, atol=2e-5, rtol=0)
    # by hand: [1, 2] @ [[1, 0], [0, 3]] + [0.5, -1] = [1.5, 5], row by row and four at once
    w = np.array([[1, 0], [0, 3]], np.float32)
    four = np.empty((4, 2), np.float32)
    _dense(np.tile(np.array([1, 2], np.float32), (4, 1)), w, np.ascontiguousarray(w.T),
           np.array([0.5, -1], np.float32), four)
    assert four.tolist() == [[1.5, 5.0]] * 4
    one = np.empty((1, 2), np.float32)
    _dense(np.array([[1, 2]], np.float32), w, NONE, np.array([0.5, -1], np.float32), one)
    assert one.tolist() == [[1.5, 5.0]]


def test_the_fast_tanh_is_tanh_within_float32_rounding():
    x = np.linspace(-12.0, 12.0, 200_001).astype(np.float32)
    exact = np.tanh(x.astype(np.float64))
    got = np.array([_tanh(v) for v in x[::97]])
    np.testing.assert_allclose(got, exact[::97], atol=4e-7, rtol=0)
    y = x.copy()
    _activate(y, list(ACTIVATIONS).index("tanh"))
    np.testing.assert_allclose(y, exact, atol=4e-7, rtol=0)
    assert _tanh(np.float32(30.0)) == pytest.approx(1.0, abs=1e-7)      # saturates


@pytest.mark.parametrize("name", list(ACTIVATIONS))
def test_every_activation_matches_torch(name):
    x = np.linspace(-9.0, 9.0, 20_001).astype(np.float32)
    want = ACTIVATIONS[name]()(torch.from_numpy(x)).numpy()
    got = x.copy()
    _activate(got, list(ACTIVATIONS).index(name))
    np.testing.assert_allclose(got, want, atol=1e-6 * max(1.0, np.abs(want).max()), rtol=1e-6)


def test_slot_draws_are_one_block_per_slot():
    g1, g2 = torch.Generator().manual_seed(5), torch.Generator().manual_seed(5)
    noise, u = slot_draws(g1, 4, 2, 3, 8, False)
    assert noise.shape == (4, 2, 3, 8) and u.shape == (4, 2, 3)
    np.testing.assert_array_equal(noise, torch.randn(4, 2, 3, 8, generator=g2).numpy())
    np.testing.assert_array_equal(u, torch.rand(4, 2, 3, generator=g2).numpy())
    z, v = slot_draws(None, 4, 2, 3, 8, True)
    assert not z.any() and not v.any()


def test_actors_for_another_observation_are_refused(params):
    p = with_overrides(params, {**SMALL, "training.observation": "paper"})
    runner = Runner("happo", p, 0)
    env = runner.make_env(0)
    env.reset()
    with pytest.raises(ValueError, match="derived observation of this scenario"):
        decide_tasks(Acting(runner.algo.actors, True), "derived", env, None, True)


def test_the_compiled_linear_rule_is_its_reference(params):
    """obs-rule's offloader (lain.decision_kernels.decide_slot_rule) against its numpy
    reference (lain.decisions.decide_slot with ObsRule.choose), per env weights: the same
    actions at every slot of an episode."""
    from lain.decisions import decide_slot
    from lain.env import BatchedEnv
    from lain.obs_rule import ObsRule
    p = with_overrides(params, SMALL)
    rng = np.random.default_rng(0)
    rule = ObsRule(rng.standard_normal((2, 11)))
    env = BatchedEnv(p.scenario, n_envs=4, seed=2)
    step = env.reset()
    n_active = 0
    for _ in range(p.scenario.slots):
        fast = rule(env, step)
        np.testing.assert_array_equal(fast, decide_slot(env, rule.choose))
        n_active += int(step.active.sum())
        step = env.step(fast)
    assert n_active > 0


def test_the_compiled_cap_blind_rule_is_its_reference(params):
    """The cap-blind rule (features seen without the upload cap) compiled against its numpy
    reference (decide_slot on SlotDecisions(env, cap_blind=True)): the same actions at every
    slot, at 2 MHz, where the cap binds and the cap-blind rule chooses otherwise than obs-rule."""
    from lain.decisions import decide_slot
    from lain.env import BatchedEnv
    from lain.obs_rule import HAND_RULES, ObsRule, hand_weights
    p = with_overrides(params, {"scenario.n_uavs": 4, "scenario.slots": 16,
                                "scenario.epoch_slots": 8, "scenario.channel.bandwidth_hz": 2e6})
    rng = np.random.default_rng(0)
    w = np.vstack([hand_weights(HAND_RULES["admissible > slack > energy"]),
                   rng.standard_normal(11)])
    blind, aware = ObsRule(w, cap_blind=True), ObsRule(w)
    env = BatchedEnv(p.scenario, n_envs=4, seed=2)
    step = env.reset()
    n_differ = 0
    for _ in range(p.scenario.slots):
        fast = blind(env, step)
        np.testing.assert_array_equal(fast, decide_slot(SlotDecisions(env, cap_blind=True),
                                                        blind.choose))
        n_differ += int((fast != aware(env, step)).sum())
        step = env.step(fast)
    assert n_differ > 0, "the cap never bound: the cap-blind path was not exercised"
