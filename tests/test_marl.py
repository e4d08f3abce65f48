"""HAPPO / D-HAPPO mechanics (lain.marl): ratio 1 in the first epoch, the compound factor,
masks, GAE, determinism, checkpoints and resume, trained policies as offloaders.

The tests that need a rollout or a training run play a tiny real scenario (`tiny`: a few UAVs,
6 slots of at most 4 tasks, a few parallel episodes) through the Runner's own BatchedEnv
factory, the per-task decisions of lain.decisions and the compiled acting; the others check
the actors, the formulas and the masked categorical on hand-made inputs. The learning tests on
the real simulator are in test_marl_learning.py.
"""
from __future__ import annotations

import copy

import numpy as np
import pandas as pd
import pytest
import torch

from lain.config import ConfigError, load_params, parse_params, with_overrides
from lain.env import BatchedEnv, run
from lain.marl import CheckpointError, load_policy, train, train_seeds
from lain.marl.acting import decide_tasks
from lain.marl.actors import (DiffusionActor, MLPActor, Tanh, draw_latents, log_prob_and_entropy,
                              masked_probs, sample_actions, slot_log_prob_and_entropy)
from lain.marl.happo import AgentBatch, agent_ratio, happo_actor_loss, next_factor
from lain.marl.rollout import Rollout, gae
from lain.marl.speed.compiled_acting import slot_draws
from lain.marl.speed.tanh import tanh_scalar
from lain.marl.train import Runner, default_env_factory

METHODS = ("happo", "dhappo")
# Hand-made actors: an observation of 8 columns, 3 destinations' rows of 2 features in columns
# 0-5 and the task's two columns (size, time to deadline) that the head reads beside each row.
OBS, N_DEST, DEST, TASK = 8, 3, slice(0, 6), (6, 7)


@pytest.fixture(scope="module")
def base_params():
    return load_params("params.yaml")


def tiny(base, **extra):
    """A tiny training config on the real simulator: 3 UAVs, 6 slots of at most 4 tasks, 4
    parallel episodes, 4 updates of one episode each; no validation curve. hidden 32: not
    below the DestHead's width (HIDDEN_BELOW_WIDTH)."""
    o = {"scenario.n_uavs": 3, "scenario.slots": 6, "scenario.epoch_slots": 3,
         "scenario.k_pull": 4, "training.n_envs": 4, "training.total_env_steps": 4 * 6 * 4,
         "training.hidden": 32, "training.latent_dim": 4, "training.diffusion_steps": 3,
         "training.minibatch_size": 32, "training.ppo_epochs": 2,
         "training.checkpoint_every_updates": 2, "training.device": "cpu",
         "training.torch_threads": 1, "training.eval_every_updates": 0}
    o.update(extra)
    return with_overrides(base, o)


def runner_and_rollout(params, method, seed=0):
    r = Runner(method, params, seed=seed)          # make_env None: the Runner's BatchedEnvs
    ro, _ = r.collect()
    return r, ro


def idle(ro: Rollout) -> torch.Tensor:
    """(T, E, U): the (sub-step, env, agent) where the agent decided no task."""
    return ~ro.active[..., 0]


# --- the first epoch's ratio -----------------------------------------------------------------
@pytest.mark.parametrize("method, credit", [("happo", "team"), ("dhappo", "team"),
                                            ("happo", "agent"), ("dhappo", "agent")])
def test_first_minibatch_ratio_is_exactly_one(base_params, method, credit):
    """Before any step, the update re-evaluates each policy on the stored noise: ratio == 1."""
    params = tiny(base_params, **{"training.n_envs": 8, "training.credit": credit})
    r, ro = runner_and_rollout(params, method)
    assert all(len(AgentBatch.of(ro, u)) > 32 for u in range(3))   # several minibatches
    info = r.algo.update(ro, r.rng, r.gen)
    assert info["first_ratio_dev"] == 0.0


@pytest.mark.parametrize("method", METHODS)
def test_evaluation_in_chunks_is_the_whole_batch_at_once(base_params, method, monkeypatch):
    """HAPPO.evaluate runs EVAL_CHUNK samples at a time: in order, none lost, the same values."""
    import lain.marl.happo as happo
    r, ro = runner_and_rollout(tiny(base_params), method)
    b = AgentBatch.of(ro, 0)
    whole = r.algo.evaluate(0, b)
    monkeypatch.setattr(happo, "EVAL_CHUNK", 7)
    assert len(b) > 7 and len(b) % 7
    chunked = r.algo.evaluate(0, b)
    assert chunked[0].shape == whole[0].shape == (len(b), 1)
    torch.testing.assert_close(chunked[0], whole[0], rtol=0, atol=1e-6)
    if method == "dhappo":
        torch.testing.assert_close(chunked[1], whole[1], rtol=0, atol=1e-6)
    else:
        assert chunked[1] is None and whole[1] is None


@pytest.mark.parametrize("method", METHODS)
def test_rollout_actions_were_drawn_from_the_logits_the_update_evaluates(base_params, method):
    """Replaying the run's generator slot by slot (slot_draws: the latents, then one uniform
    per decision) gives the stored noise exactly, and the inverse-CDF draw on the logits of
    the torch actor (on the stored observation and noise) gives the stored action of every
    decision; HAPPO.evaluate's log-probs of those actions are the actor's, step by step, up to
    float rounding of a different batch size."""
    r = Runner(method, tiny(base_params), seed=0)
    replay = torch.Generator()
    replay.set_state(r.gen.get_state())
    ro, _ = r.collect()
    T, E, U = ro.active.shape[:3]
    assert ro.noise.shape[-1] == (4 if method == "dhappo" else 0)
    ends = ro.slot_end.nonzero().squeeze(-1).tolist()
    assert len(ends) == 6 and ends[-1] == T - 1                    # one slot_end per slot
    start, choices = 0, 0
    with torch.no_grad():
        for end in ends:
            noise, uniform = slot_draws(replay, end + 1 - start, E, U, r.algo.noise_dim,
                                        deterministic=False)
            assert torch.equal(ro.noise[start:end + 1], torch.from_numpy(noise))
            for j, t in enumerate(range(start, end + 1)):
                for u, actor in enumerate(r.algo.actors):
                    act = ro.active[t, :, u, 0]
                    logits = actor(ro.obs[t, :, u], ro.noise[t, :, u]).logits
                    drawn = sample_actions(logits, ro.allowed[t, :, u], None,
                                           uniform=torch.from_numpy(uniform[j, :, u]))
                    assert torch.equal(drawn[act], ro.actions[t, act, u])
                    choices += int((ro.allowed[t, act, u, :, 0].sum(-1) > 1).sum())
            start = end + 1
    assert start == T and choices > 20                 # decisions that had a choice to make
    for u, actor in enumerate(r.algo.actors):
        b = AgentBatch.of(ro, u)
        again = r.algo.evaluate(u, b)[0][:, 0]
        with torch.no_grad():   # per step, as in the rollout
            rows = [log_prob_and_entropy(actor(ro.obs[t, :, u], ro.noise[t, :, u]).logits,
                                         ro.allowed[t, :, u], ro.actions[t, :, u],
                                         ro.active[t, :, u].float())[0] for t in range(T)]
        stepwise = torch.cat(rows)[b.idx]
        torch.testing.assert_close(stepwise, again, rtol=1e-5, atol=1e-5)


def test_diffusion_noise_is_what_makes_samples_differ():
    torch.manual_seed(0)
    actor = DiffusionActor(OBS, N_DEST, 16, "tanh", 4, 3, DEST, TASK)
    obs = torch.randn(3, OBS)
    z1, z2 = torch.randn(3, 4), torch.randn(3, 4)
    assert torch.equal(actor(obs, z1).logits, actor(obs, z1).logits)
    assert not torch.allclose(actor(obs, z1).logits, actor(obs, z2).logits)


def test_deterministic_draws_are_zero_latents_unless_a_latent_is_sampled():
    """slot_draws: deterministic, z_K = 0 and no uniforms (argmax); with sample_latent the
    prior's draw (draw_latents); sampling, the latents and then one uniform per decision."""
    g = lambda: torch.Generator().manual_seed(5)                  # noqa: E731
    noise, uniform = slot_draws(g(), 2, 3, 4, 6, deterministic=True)
    assert noise.shape == (2, 3, 4, 6) and uniform.shape == (2, 3, 4)
    assert not noise.any() and not uniform.any()
    noise, uniform = slot_draws(g(), 2, 3, 4, 6, deterministic=True, sample_latent=True)
    assert noise.any() and not uniform.any()
    np.testing.assert_array_equal(noise, draw_latents(g(), 2, 3, 4, 6).numpy())
    noise, uniform = slot_draws(g(), 2, 3, 4, 6, deterministic=False)
    ref = g()
    np.testing.assert_array_equal(noise, draw_latents(ref, 2, 3, 4, 6).numpy())
    np.testing.assert_array_equal(uniform, torch.rand((2, 3, 4), generator=ref).numpy())
    noise, uniform = slot_draws(g(), 2, 3, 4, 0, deterministic=False)     # the MLP actor
    assert noise.shape == (2, 3, 4, 0)
    np.testing.assert_array_equal(uniform, torch.rand((2, 3, 4), generator=g()).numpy())


# 16: fewer hidden units than the DestHead's per-destination layer (32) is wide, whose zero
# bias the compiled acting once read past the end of
@pytest.mark.parametrize("hidden", [32, 16])
def test_deterministic_acting_decodes_the_zero_latent_to_its_most_probable_destination(
        base_params, hidden):
    """Validation and evaluation (decide_tasks, deterministic): every decision of an episode
    stores z_K = 0 and takes the allowed destination of highest logit of its actor on it."""
    params = tiny(base_params, **{"training.hidden": hidden})
    r = Runner("dhappo", params, seed=0)
    with torch.no_grad():
        for actor in r.algo.actors:         # weights scaled up: logits far from a tie
            for p in actor.parameters():
                p.mul_(3.0)
    acting = r.algo.acting()
    env = BatchedEnv(params.scenario, 2, seed=3)
    env.reset()
    decided = 0
    for _ in range(params.scenario.slots):
        rec = decide_tasks(acting, "paper", env, None, deterministic=True)
        assert rec.noise.shape[-1] == 4 and not rec.noise.any()
        J = rec.actions.shape[0]
        assert np.array_equal(rec.slot[:, :, :J].transpose(2, 0, 1), rec.actions)
        assert not rec.slot[:, :, J:].any()
        for u, actor in enumerate(r.algo.actors):
            with torch.no_grad():
                logits = actor(torch.from_numpy(rec.obs[:, :, u]).flatten(0, 1),
                               torch.zeros(J * 2, 4)).logits[..., 0]
            allowed = torch.from_numpy(rec.allowed[:, :, u]).flatten(0, 1)
            want = torch.where(allowed, logits, -torch.inf).argmax(-1).view(J, 2).numpy()
            act = rec.active[:, :, u]
            assert np.array_equal(rec.actions[:, :, u][act], want[act])
            decided += int(act.sum())
        env.step(rec.slot)
    assert decided > 10


# --- the compound factor --------------------------------------------------------------------
@pytest.mark.parametrize("method", METHODS)
def test_factor_is_product_of_previously_updated_agents_ratios(base_params, method):
    r, ro = runner_and_rollout(tiny(base_params), method)
    before = copy.deepcopy(r.algo.actors)
    r.algo.trace = []
    r.algo.update(ro, r.rng, r.gen)
    order = [agent for agent, _ in r.algo.trace]
    assert sorted(order) == list(range(len(r.algo.actors)))
    n = ro.dones.numel()                    # samples: (sub-step, env) pairs
    expected = torch.ones(n)
    for agent, factor in r.algo.trace:
        torch.testing.assert_close(factor, expected, rtol=1e-5, atol=1e-6)
        b = AgentBatch.of(ro, agent)   # direct: new / old probability of this agent's actions
        with torch.no_grad():
            old = slot_log_prob_and_entropy(before[agent](b.obs, b.noise).logits, b.allowed,
                                            b.actions)[0]
            new = slot_log_prob_and_entropy(r.algo.actors[agent](b.obs, b.noise).logits,
                                            b.allowed, b.actions)[0]
        ratio = torch.ones(n)           # 1 where the agent decided no task
        ratio[b.idx] = torch.exp(new - old)[:, 0]
        expected = expected * ratio
    assert not torch.allclose(expected, torch.ones(n))   # the agents did move


def test_agent_order_is_fresh_every_update(base_params):
    params = tiny(base_params, **{"scenario.n_uavs": 4})
    r, _ = runner_and_rollout(params, "happo")
    orders = set()
    for _ in range(6):
        ro, _ = r.collect()
        r.algo.trace = []
        r.algo.update(ro, r.rng, r.gen)
        orders.add(tuple(a for a, _ in r.algo.trace))
    assert all(sorted(o) == [0, 1, 2, 3] for o in orders)
    assert len(orders) > 1


def test_next_factor_leaves_inactive_samples_alone():
    f = torch.tensor([1.0, 2.0, 3.0, 4.0])
    out = next_factor(f, torch.tensor([1, 3]), torch.tensor([1.0, 1.5]))
    torch.testing.assert_close(out, torch.tensor([1.0, 2.0, 3.0, 6.0]))
    assert torch.equal(f, torch.tensor([1.0, 2.0, 3.0, 4.0]))


def test_agent_ratio_is_the_decided_tasks_probability_ratio():
    """One task per decision: exp(new - old) of it; a sample marked inactive has ratio 1."""
    new = torch.tensor([[0.1], [-0.3], [2.0]])
    old = torch.tensor([[0.0], [0.2], [1.5]])
    active = torch.tensor([[1.0], [1.0], [0.0]])
    ratio = agent_ratio(new, old, active)
    assert ratio.shape == (3,)
    # by hand: e^0.1 = 1.10517092, e^-0.5 = 0.60653066, e^0 = 1
    assert ratio.tolist() == pytest.approx([1.10517092, 0.60653066, 1.0], abs=1e-6)


def test_one_agent_happo_is_ppo(base_params):
    """With one agent the factor stays 1 and the loss is PPO's clipped surrogate."""
    params = tiny(base_params, **{"scenario.n_uavs": 1})
    r, ro = runner_and_rollout(params, "happo")
    assert ro.active.shape[2] == 1 and ro.active.any()
    r.algo.trace = []
    r.algo.update(ro, r.rng, r.gen)
    [(agent, factor)] = r.algo.trace
    assert agent == 0 and torch.equal(factor, torch.ones_like(factor))
    g = torch.Generator().manual_seed(0)
    logp, old, adv = torch.randn(50, generator=g), torch.randn(50, generator=g), \
        torch.randn(50, generator=g)
    ratio = torch.exp(logp - old)
    loss = happo_actor_loss(ratio, adv, torch.ones(50), 0.2)
    ppo = -torch.mean(torch.minimum(ratio * adv, torch.clamp(ratio, 0.8, 1.2) * adv))
    torch.testing.assert_close(loss, ppo)


# --- masks -----------------------------------------------------------------------------------
def random_masked(B=64, D=5, K=6, seed=0):
    g = torch.Generator().manual_seed(seed)
    logits = torch.randn(B, D, K, generator=g) * 3
    allowed = torch.rand(B, D, K, generator=g) > 0.5
    allowed[:, 0] = True
    logits[~allowed] += 1000.0       # masked destinations look irresistible
    return logits, allowed, g


def test_masked_destinations_are_never_sampled_and_have_zero_probability():
    logits, allowed, g = random_masked()
    for _ in range(200):
        a = sample_actions(logits, allowed, g)
        assert torch.gather(allowed, 1, a.unsqueeze(1)).all()
    a = sample_actions(logits, allowed, None, deterministic=True)
    assert torch.gather(allowed, 1, a.unsqueeze(1)).all()
    p = masked_probs(logits, allowed)
    assert torch.all(p[~allowed] == 0.0)
    torch.testing.assert_close(p.sum(1), torch.ones(p.shape[0], p.shape[2]))
    taken, ent = slot_log_prob_and_entropy(logits, allowed, a)
    assert torch.isfinite(taken).all() and torch.isfinite(ent).all()


def test_sampling_follows_masked_probabilities():
    logits = torch.tensor([[0.0, 1.0, 2.0, 5.0]]).T.unsqueeze(0).repeat(4000, 1, 1)  # (B, D, 1)
    allowed = torch.tensor([True, True, True, False]).view(1, 4, 1).expand(4000, 4, 1)
    g = torch.Generator().manual_seed(1)
    a = sample_actions(logits, allowed, g).squeeze(1)
    freq = torch.bincount(a, minlength=4).float() / 4000
    p = masked_probs(logits[:1], allowed[:1])[0, :, 0]
    assert freq[3] == 0 and torch.allclose(freq, p, atol=0.03)


def test_log_prob_and_entropy_match_torch_categorical():
    logits, allowed, g = random_masked(B=8, D=5, K=3, seed=2)
    a = sample_actions(logits, allowed, g)
    taken, ent = slot_log_prob_and_entropy(logits, allowed, a)
    ref = torch.distributions.Categorical(logits=torch.where(allowed, logits, -1e9).transpose(1, 2))
    torch.testing.assert_close(taken, ref.log_prob(a), rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(ent, ref.entropy(), rtol=1e-5, atol=1e-5)


def test_tanh_is_tanh_within_float32_rounding_and_its_gradient_is_one_minus_y_squared():
    x = torch.linspace(-12.0, 12.0, 200_001)
    exact = torch.tanh(x.double())
    assert (Tanh()(x).double() - exact).abs().max() < 4e-7
    # the acting fast path's function, element for element (within the last bit: the
    # vectorised loop may contract multiply-adds where the scalar call does not)
    np.testing.assert_array_max_ulp(
        Tanh()(x[::97]).numpy(), np.array([tanh_scalar(v) for v in x[::97].numpy()], np.float32),
        maxulp=1)
    # non-contiguous input; other dtypes through torch's own tanh
    w = torch.randn(6, 8)
    assert torch.equal(Tanh()(w.t()), Tanh()(w.t().contiguous()))
    assert torch.equal(Tanh()(w.double()), torch.tanh(w.double()))
    # by hand: tanh(0.5) = 0.46211716, d/dx = 1 - 0.46211716^2 = 0.78644773
    v = torch.tensor([0.5, 0.0, -20.0], requires_grad=True)
    y = Tanh()(v)
    y.sum().backward()
    assert y.detach().tolist() == pytest.approx([0.46211716, 0.0, -1.0], abs=2e-7)
    assert v.grad.tolist() == pytest.approx([0.78644773, 1.0, 0.0], abs=2e-7)
    assert torch.autograd.gradcheck(Tanh(), (torch.randn(50, 3, dtype=torch.float64,
                                                         requires_grad=True),))
    # no parameters: a checkpoint made with torch's nn.Tanh loads into it
    old = torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.Tanh())
    new = torch.nn.Sequential(torch.nn.Linear(3, 4), Tanh())
    new.load_state_dict(old.state_dict())
    q = torch.randn(8, 3)
    assert torch.allclose(new(q), old(q), atol=2.5e-7, rtol=0)


def test_masked_categorical_gradient_is_exact():
    g = torch.Generator().manual_seed(3)
    z = torch.randn(4, 5, 3, generator=g, dtype=torch.double, requires_grad=True)
    allowed = torch.rand(4, 5, 3, generator=g) > 0.4
    allowed[:, 0] = True
    a = sample_actions(z.detach(), allowed, g)
    assert torch.autograd.gradcheck(
        lambda x: slot_log_prob_and_entropy(x, allowed.double(), a), (z,))


@pytest.mark.parametrize("method", METHODS)
def test_samples_without_a_decision_contribute_nothing(base_params, method):
    """An agent's batch holds only the sub-steps where it decided a task: garbage where it
    decided none (its observation, noise, stored action and mask there) leaves the whole
    update unchanged."""
    params = tiny(base_params)
    r, ro = runner_and_rollout(params, method)
    none = idle(ro)
    assert none.any() and (~none).any()
    # what the rollout stores where nothing was decided: action 0 (local), only local allowed
    assert not ro.actions[none].any()
    assert ro.allowed[none][:, 0].all() and not ro.allowed[none][:, 1:].any()
    r2, ro2 = runner_and_rollout(params, method)          # the same, from the same seed
    assert torch.equal(ro.actions, ro2.actions) and torch.equal(ro.obs, ro2.obs)
    g = torch.Generator().manual_seed(1)
    D = params.scenario.n_dest
    ro2.obs[none] = 1e3 * torch.randn(ro2.obs[none].shape, generator=g)
    ro2.noise[none] = torch.randn(ro2.noise[none].shape, generator=g)
    ro2.actions[none] = torch.randint(1, D, ro2.actions[none].shape, generator=g)
    ro2.allowed[none] = True                               # any destination where none was
    for u in range(ro.obs.shape[2]):
        b = AgentBatch.of(ro, u)
        assert len(b) == int(ro.active[:, :, u].sum()) and bool(b.active.all())
        assert torch.equal(b.obs, AgentBatch.of(ro2, u).obs)
    info1 = r.algo.update(ro, r.rng, r.gen)
    info2 = r2.algo.update(ro2, r2.rng, r2.gen)
    assert info1.keys() == info2.keys()
    for k in info1:
        assert info1[k] == info2[k] or (np.isnan(info1[k]) and np.isnan(info2[k])), k
    for a1, a2 in zip(r.algo.actors, r2.algo.actors):
        for p1, p2 in zip(a1.parameters(), a2.parameters()):
            assert torch.equal(p1, p2)


# --- GAE -------------------------------------------------------------------------------------
def test_gae_three_steps_by_hand():
    r = torch.tensor([[1.0], [2.0], [3.0]])
    v = torch.tensor([[0.5], [1.0], [1.5], [2.0]])
    live = torch.zeros(3, 1, dtype=torch.bool)
    adv, ret = gae(r, v, live, gamma=0.9, lam=0.8)
    # deltas: 1 + .9*1 - .5 = 1.4; 2 + .9*1.5 - 1 = 2.35; 3 + .9*2 - 1.5 = 3.3 (bootstrap V(s_3))
    want = torch.tensor([[1.4 + 0.72 * (2.35 + 0.72 * 3.3)], [2.35 + 0.72 * 3.3], [3.3]])
    torch.testing.assert_close(adv, want)
    torch.testing.assert_close(ret, want + v[:-1])
    done = torch.tensor([[False], [True], [False]])        # the episode ends after step 1
    adv, _ = gae(r, v, done, gamma=0.9, lam=0.8)
    # step 1 is terminal: delta = 2 - 1 = 1, no bootstrap and nothing flows back from step 2
    torch.testing.assert_close(adv, torch.tensor([[1.4 + 0.72 * 1.0], [1.0], [3.3]]))


def test_gae_per_agent_is_each_agents_own_recursion():
    """Rewards and values with an agent axis: each agent's advantages are the 1-D recursion
    on its own column (agent 0 is the hand-computed case above)."""
    r = torch.tensor([[[1.0, 0.0]], [[2.0, 4.0]], [[3.0, -1.0]]])          # (T 3, E 1, U 2)
    v = torch.tensor([[[0.5, 0.0]], [[1.0, 1.0]], [[1.5, 0.0]], [[2.0, 2.0]]])
    done = torch.tensor([[False], [True], [False]])
    adv, ret = gae(r, v, done, gamma=0.9, lam=0.8)
    assert adv.shape == ret.shape == (3, 1, 2)
    torch.testing.assert_close(adv[:, :, 0], torch.tensor([[1.4 + 0.72], [1.0], [3.3]]))
    # agent 1: deltas 0 + .9*1 - 0 = .9; 4 - 1 = 3 (terminal); -1 + .9*2 - 0 = .8
    torch.testing.assert_close(adv[:, :, 1], torch.tensor([[0.9 + 0.72 * 3.0], [3.0], [0.8]]))
    torch.testing.assert_close(ret, adv + v[:-1])


def hand_rollout(per_agent: bool) -> Rollout:
    """One env, two agents, one slot of two per-task decisions (sub-steps), every value 0.
    Agent 0's tasks earn 1 then 2, agent 1's 0 then 3."""
    T, E, U, D = 2, 1, 2, 3
    own = torch.tensor([[[1.0, 0.0]], [[2.0, 3.0]]])                       # (T, E, U)
    return Rollout(obs=torch.zeros(T, E, U, 5), state=torch.zeros(T, E, 4),
                   allowed=torch.ones(T, E, U, D, 1, dtype=torch.bool),
                   active=torch.ones(T, E, U, 1, dtype=torch.bool),
                   actions=torch.zeros(T, E, U, 1, dtype=torch.int64),
                   noise=torch.zeros(T, E, U, 0),
                   values=torch.zeros((T + 1, E, U) if per_agent else (T + 1, E)),
                   rewards=own if per_agent else own.mean(-1),
                   dones=torch.tensor([[False], [True]]),
                   slot_end=torch.tensor([False, True]))


@pytest.mark.parametrize("credit", ["team", "agent"])
def test_advantages_credit_each_agent_with_its_own_reward(base_params, credit):
    """training.credit: 'agent' gives each agent the GAE of its own rewards, 'team' one GAE of
    their mean; substep_gamma 0.5 and lambda 1 carry half of the slot's second reward back."""
    params = tiny(base_params, **{"scenario.n_uavs": 2, "training.credit": credit,
                                  "training.substep_gamma": 0.5, "training.gae_lambda": 1.0})
    r = Runner("happo", params, seed=0)
    ro = hand_rollout(credit == "agent")
    assert ro.per_agent == (credit == "agent")
    adv, returns, _ = r.algo.advantages(ro)
    if credit == "agent":   # agent 0: 1 + .5 * 2, 2; agent 1: 0 + .5 * 3, 3
        want = torch.tensor([[[2.0, 1.5]], [[2.0, 3.0]]])
    else:                   # the mean: .5 + .5 * 2.5, 2.5
        want = torch.tensor([[1.75], [2.5]])
    torch.testing.assert_close(adv, want)
    torch.testing.assert_close(returns, want)            # every value was 0


def test_agent_credit_gives_the_critic_a_value_per_agent(base_params):
    """With credit 'agent' the rollout stores each agent's own reward (the team's is their
    mean, same seed, same actions: 0 where the agent decided no task) and a value per agent,
    and the critic learns each agent's own return."""
    team = Runner("happo", tiny(base_params, **{"training.credit": "team"}), seed=0)
    agent = Runner("happo", tiny(base_params, **{"training.credit": "agent"}), seed=0)
    ro_t, _ = team.collect()
    ro_a, _ = agent.collect()
    T, E, U = ro_a.active.shape[:3]
    assert ro_a.per_agent and not ro_t.per_agent
    assert ro_a.rewards.shape == (T, E, U) and ro_a.values.shape == (T + 1, E, U)
    assert ro_t.rewards.shape == (T, E) and ro_t.values.shape == (T + 1, E)
    assert torch.equal(ro_a.actions, ro_t.actions)
    torch.testing.assert_close(ro_a.rewards.mean(-1), ro_t.rewards)
    assert not ro_a.rewards[idle(ro_a)].any() and ro_a.rewards.any()
    assert agent.algo.critic(ro_a.state[0]).shape == (E, U)
    info = agent.algo.update(ro_a, agent.rng, agent.gen)
    assert info["first_ratio_dev"] == 0.0 and np.isfinite(info["value_loss"])
    assert -1.0 <= info["value_ev"] <= 1.0 or np.isnan(info["value_ev"])


def test_explained_variance_by_hand():
    from lain.marl.happo import explained_variance
    ret = torch.tensor([1.0, 2.0, 3.0, 4.0])                     # variance 1.25
    assert explained_variance(ret, ret) == 1.0
    assert explained_variance(torch.full((4,), 2.5), ret) == pytest.approx(0.0, abs=1e-7)
    # residuals [0, 0, 0, 1]: variance 3/16 -> 1 - 0.1875 / 1.25 = 0.85
    assert explained_variance(torch.tensor([1.0, 2.0, 3.0, 3.0]), ret) == pytest.approx(0.85)
    assert np.isnan(explained_variance(ret, torch.ones(4)))


# --- determinism, checkpoints, resume --------------------------------------------------------
def weights(path):
    return torch.load(path, weights_only=True)["algo"]["actors"]



@pytest.mark.parametrize("method, credit", [("happo", "team"), ("dhappo", "team"),
                                            ("dhappo", "agent")])
def test_same_seed_same_curve_and_resume_is_exact(base_params, method, credit, tmp_path):
    params = tiny(base_params, **{"training.credit": credit})
    full = train(method, params, 3, tmp_path / "full", progress=False)
    again = train(method, params, 3, tmp_path / "again", progress=False)
    pd.testing.assert_frame_equal(full.curve(), again.curve())
    assert full.updates == 4 and len(full.curve()) == 4
    assert (full.curve()["episodes"] == 4).all()          # one episode of each env per update

    # interrupted during update 3 (after the checkpoint of update 2), then resumed
    envs = default_env_factory(params, 3)

    def flaky(update):
        if update == 3 and not flaky.fired:
            flaky.fired = True
            raise KeyboardInterrupt
        return envs(update)
    flaky.fired = False
    with pytest.raises(KeyboardInterrupt):
        train(method, params, 3, tmp_path / "cut", progress=False, make_env=flaky)
    assert flaky.fired and len(pd.read_csv(tmp_path / "cut" / "curve.csv")) == 3
    resumed = train(method, params, 3, tmp_path / "cut", progress=False, make_env=flaky)
    pd.testing.assert_frame_equal(full.curve(), resumed.curve())
    for a, b in zip(weights(full.checkpoint), weights(resumed.checkpoint)):
        for k in a:
            assert torch.equal(a[k], b[k]), k


def test_different_seed_different_curve(base_params, tmp_path):
    params = tiny(base_params, **{"training.total_env_steps": 48})
    a = train("happo", params, 1, tmp_path / "a", progress=False)
    b = train("happo", params, 2, tmp_path / "b", progress=False)
    assert not a.curve()["policy_loss"].equals(b.curve()["policy_loss"])


def test_longer_budget_continues_a_finished_run(base_params, tmp_path):
    short = tiny(base_params, **{"training.total_env_steps": 48})
    assert train("happo", short, 0, tmp_path / "r", progress=False).updates == 2
    res = train("happo", tiny(base_params), 0, tmp_path / "r", progress=False)
    ref = train("happo", tiny(base_params), 0, tmp_path / "ref", progress=False)
    assert res.updates == 4
    pd.testing.assert_frame_equal(res.curve(), ref.curve())


def test_unreadable_checkpoint_is_an_error_not_a_restart(base_params, tmp_path):
    (tmp_path / "checkpoint.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        train("happo", tiny(base_params), 0, tmp_path, progress=False)
    assert (tmp_path / "checkpoint.pt").read_bytes() == b"not a checkpoint"


@pytest.mark.parametrize("change, key", [
    ({"training.hidden": 8}, "training.hidden"),
    ({"training.clip": 0.1}, "training.clip"),
    ({"training.observation": "derived"}, "training.observation"),
    ({"scenario.k_pull": 5}, "scenario.k_pull"),
])
def test_checkpoint_of_another_run_is_refused(base_params, tmp_path, change, key):
    params = tiny(base_params, **{"training.total_env_steps": 24})
    train("happo", params, 0, tmp_path, progress=False)
    with pytest.raises(CheckpointError, match=key.replace(".", r"\.") + ": checkpoint"):
        train("happo", with_overrides(params, change), 0, tmp_path, progress=False)
    with pytest.raises(CheckpointError, match="method"):
        train("dhappo", params, 0, tmp_path, progress=False)
    with pytest.raises(CheckpointError, match="seed"):
        train("happo", params, 1, tmp_path, progress=False)


def test_interrupted_save_keeps_the_previous_checkpoint(base_params, tmp_path, monkeypatch):
    params = tiny(base_params, **{"training.total_env_steps": 24})
    res = train("happo", params, 0, tmp_path, progress=False)
    good = res.checkpoint.read_bytes()

    def broken_save(obj, f, *a, **k):
        f.write(b"half a checkpoint")
        raise KeyboardInterrupt
    monkeypatch.setattr(torch, "save", broken_save)
    with pytest.raises(KeyboardInterrupt):
        train("happo", tiny(base_params, **{"training.total_env_steps": 48}), 0, tmp_path,
              progress=False)
    assert res.checkpoint.read_bytes() == good


# --- policies for evaluation -----------------------------------------------------------------
@pytest.mark.parametrize("method", METHODS)
def test_checkpoint_loads_as_an_offloader(base_params, tmp_path, method):
    params = tiny(base_params, **{"training.total_env_steps": 24})
    res = train(method, params, 0, tmp_path, progress=False)
    policy = load_policy(res.checkpoint)
    env = BatchedEnv(params.scenario, 3, seed=7)       # unseen episodes, another batch size
    step = env.reset()
    for _ in range(params.scenario.slots):
        actions = policy(env, step)
        assert actions.shape == (3, 3, 4) and actions.dtype == np.int64
        assert np.array_equal(actions, policy(env, step))          # deterministic
        step = env.step(actions)                                    # raises if masked
    assert (env.metrics()["episode"] == 0).all() and len(env.metrics()) == 3
    # a whole episode through lain.env.run: the same episode, the same decisions
    again = run(BatchedEnv(params.scenario, 3, seed=7), policy)
    pd.testing.assert_frame_equal(again, env.metrics().tail(3).reset_index(drop=True))
    sampler = load_policy(res.checkpoint, deterministic=False, seed=1)
    assert run(BatchedEnv(params.scenario, 3, seed=7), sampler)["completion_ratio"].notna().all()
    other_k = BatchedEnv(with_overrides(params, {"scenario.k_pull": 5}).scenario, 2)
    with pytest.raises(CheckpointError, match=r"k_pull 4 \(trained\) vs 5 \(this env\)"):
        policy(other_k, other_k.reset())
    other_u = BatchedEnv(with_overrides(params, {"scenario.n_uavs": 2}).scenario, 2)
    with pytest.raises(CheckpointError, match=r"n_agents 3 \(trained\) vs 2 \(this env\)"):
        policy(other_u, other_u.reset())


def test_load_policy_refuses_garbage(tmp_path):
    (tmp_path / "x.pt").write_bytes(b"\x00" * 10)
    with pytest.raises(CheckpointError):
        load_policy(tmp_path / "x.pt")


# --- the actors ------------------------------------------------------------------------------
def test_gradients_flow_through_the_denoising_chain():
    torch.manual_seed(0)
    actor = DiffusionActor(OBS, N_DEST, 16, "tanh", 4, 3, DEST, TASK)
    out = actor(torch.randn(10, OBS), torch.randn(10, 4))
    assert out.logits.shape == (10, N_DEST, 1)
    out.logits.sum().backward()
    for name in ("encoder", "d_z", "d_cond", "d_hidden", "d_out", "time_mlp", "decoder",
                 "obs_head"):
        grads = [p.grad for n, p in actor.named_parameters() if n.startswith(name)]
        assert grads and all(g is not None and g.abs().sum() > 0 for g in grads), name


def test_diffusion_loss_weight_zero_is_allowed(base_params):
    for w in (0.0, 0.5):
        params = tiny(base_params, **{"training.diffusion_loss_weight": w})
        r, ro = runner_and_rollout(params, "dhappo")
        info = r.algo.update(ro, r.rng, r.gen)
        assert np.isnan(info["diffusion_loss"]) == (w == 0.0)
        assert np.isfinite(info["policy_loss"])


def test_diffusion_loss_pulls_the_prior_to_the_target_latent():
    """L_diff alone, with positive weight, makes the chain's z_0 approach the target latent."""
    torch.manual_seed(0)
    actor = DiffusionActor(3, 2, 32, "tanh", 4, 5, slice(0, 2), (2,))
    obs, target = torch.randn(64, 3), torch.full((64, 4), 0.7)
    opt = torch.optim.Adam(actor.parameters(), lr=3e-3)
    g = torch.Generator().manual_seed(0)
    def gap():
        with torch.no_grad():
            return (actor(obs, torch.randn(64, 4, generator=g)).latent - target).pow(2).mean()
    start = gap()
    for _ in range(300):
        loss = actor.aux_loss(actor(obs, torch.zeros(64, 4)), target, torch.ones(64), g)
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert gap() < 0.2 * start


def test_mlp_actor_starts_near_uniform():
    actor = MLPActor(11, 5, 16, "relu", slice(0, 10), (10,))
    logits = actor(torch.randn(10, 11)).logits
    assert logits.shape == (10, 5, 1)
    p = masked_probs(logits, torch.ones(10, 5, 1))
    assert (p - 0.2).abs().max() < 0.05


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the CPU-only machine's message")
def test_cuda_asked_without_cuda_is_a_clear_error(base_params, tmp_path):
    with pytest.raises(RuntimeError, match="CUDA is not available"):
        train("happo", tiny(base_params, **{"training.device": "cuda"}), 0, tmp_path,
              progress=False)
    res = train("happo", tiny(base_params, **{"training.device": "auto",
                                              "training.total_env_steps": 24}),
                0, tmp_path / "auto", progress=False)
    assert res.updates == 1


def test_seeds_trained_side_by_side_equal_sequential_runs(base_params, tmp_path):
    # the Fig. 4 stages train their seeds in parallel processes: that must not change a result
    params = with_overrides(tiny(base_params), {
        "scenario.n_uavs": 2, "scenario.slots": 4, "scenario.epoch_slots": 2,
        "training.n_envs": 2, "training.total_env_steps": 16})
    side = train_seeds("dhappo", params, [0, 1], tmp_path / "side", workers=2, progress=False)
    assert sorted(side) == [0, 1]
    for seed in (0, 1):
        alone = train("dhappo", params, seed, tmp_path / "alone" / str(seed), progress=False)
        assert side[seed].out_dir == tmp_path / "side" / str(seed)
        assert side[seed].updates == alone.updates == 2
        pd.testing.assert_frame_equal(side[seed].curve(), alone.curve())
        for a, b in zip(weights(side[seed].checkpoint), weights(alone.checkpoint)):
            for k in a:
                assert torch.equal(a[k], b[k]), k
    assert not side[0].curve()["policy_loss"].equals(side[1].curve()["policy_loss"])


def test_dest_head_scores_every_destination_with_one_mapping():
    """The head: destination d's logit is the same mapping of the actor's features, d's own
    row of the observation and the task's columns, checked by hand; one logit per
    destination."""
    torch.manual_seed(0)
    actor = MLPActor(OBS, N_DEST, 16, "tanh", DEST, TASK)
    obs = torch.randn(4, OBS)
    logits = actor(obs).logits                                 # (4, 3, 1)
    assert logits.shape == (4, N_DEST, 1)
    head, h = actor.obs_head, actor.body(obs)
    rows = obs[:, DEST].view(4, N_DEST, 2)                     # 3 destinations x 2 features
    task = obs[:, list(TASK)]                                  # the same for every destination
    for d in range(N_DEST):   # by hand: w_2 . act(W_h h + W_g [g_d, task] + b_1) + b_2
        z = head.act(head.h_in(h) + torch.cat([rows[:, d], task], -1) @ head.f_in.weight.t())
        torch.testing.assert_close(logits[:, d], head.out(z))
    # given the features h, a destination's logit reads its own row and the task only
    with torch.no_grad():
        moved = obs.clone()
        moved[:, 2:4] += 1.0                                   # destination 1's row
        again = head(h, moved)
        assert torch.equal(again[:, [0, 2]], logits[:, [0, 2]])
        assert not torch.allclose(again[:, 1], logits[:, 1])
        moved = obs.clone()
        moved[:, TASK[0]] += 1.0                               # the task's size
        assert not torch.allclose(head(h, moved), logits)


# --- one policy over several scenarios (experiments.policy_per: uav_count) --------------------
def test_a_run_over_several_scenarios_takes_them_in_turn(base_params):
    from lain.experiments import policy_of, policy_settings, training_scenarios
    scs = training_scenarios(base_params, "default")
    assert policy_settings(base_params, "default")[0] == "default" and len(scs) == 10
    assert policy_of(base_params, "fig7_2000000") == "default"
    assert policy_of(base_params, "fig5_2") == "fig5_2"
    make = default_env_factory(base_params, 0, scs)
    for update in (0, 1, 9, 10, 13):
        assert make(update).scenario == scs[update % 10]


def test_scenarios_of_another_size_are_refused(base_params):
    from lain.experiments import training_scenarios
    two = training_scenarios(base_params, "fig5_2")
    with pytest.raises(ValueError, match="scenarios\\[0\\].*n_uavs"):
        Runner("happo", base_params, 0, scenarios=two)


def test_a_checkpoint_of_other_training_scenarios_is_refused(base_params, tmp_path):
    params = tiny(base_params, **{"training.total_env_steps": 24})
    other = with_overrides(params, {"scenario.channel.bandwidth_hz": 2.0e6}).scenario
    mix = [params.scenario, other]
    train("happo", params, 0, tmp_path, progress=False, scenarios=mix)
    with pytest.raises(CheckpointError, match="training_scenarios"):
        train("happo", params, 0, tmp_path, progress=False)
    res = train("happo", with_overrides(params, {"training.total_env_steps": 48}), 0, tmp_path,
                progress=False, scenarios=mix)      # the same run
    assert res.updates == 2


def test_unknown_trained_setting_names_the_allowed_ones(base_params):
    from lain.experiments import policy_settings
    with pytest.raises(ConfigError, match="'fig6_0.3' is not a trained setting.*allowed: "
                                          "default, fig5_2, fig5_4, fig5_8, fig5_10"):
        policy_settings(base_params, "fig6_0.3")


# --- removed settings ------------------------------------------------------------------------
REMOVED = ("decision", "actor_head", "input_scale", "dest_inputs", "latent_share",
           "action_aggregation")


@pytest.mark.parametrize("key", REMOVED)
def test_a_removed_training_option_is_refused_by_name(base_params, key):
    """The slot design's options are gone: naming one is a ConfigError that names the key,
    in an override and in a params file alike."""
    with pytest.raises(ConfigError, match=rf"^training\.{key}: unknown key"):
        with_overrides(base_params, {f"training.{key}": "slot"})
    raw = base_params.model_dump(mode="python")
    raw["training"][key] = "slot"
    with pytest.raises(ConfigError, match=rf"^training\.{key}: unknown key; allowed keys here: "
                                          r".*\bcredit\b"):
        parse_params(raw)
    raw = base_params.model_dump(mode="python")
    raw["training"]["by_method"] = {"happo": {key: "slot"}}
    with pytest.raises(ConfigError, match=rf"by_method\.happo: unknown \['{key}'\]"):
        parse_params(raw)
