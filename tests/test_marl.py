"""HAPPO / D-HAPPO mechanics (lain.marl): ratio 1 in the first epoch, the compound factor,
masks, GAE, determinism, checkpoints and resume, trained policies as offloaders.

Most tests run on FakeEnv, a tiny stand-in that implements lain.env.BatchedEnv's contract, so
they check the learner alone; the learning tests on the real simulator are in
test_marl_learning.py.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import pandas as pd
import pytest
import torch

from lain.config import load_params, with_overrides
from lain.marl import CheckpointError, load_policy, train, train_seeds
from lain.marl.actors import (DiffusionActor, MLPActor, StackedActors, Tanh, act_all,
                              log_prob_and_entropy, masked_probs, sample_actions,
                              slot_log_prob_and_entropy)
from lain.marl.buffer import gae
from lain.marl.happo import AgentBatch, agent_ratio, happo_actor_loss, next_factor
from lain.marl.tanh import tanh_scalar
from lain.marl.train import Runner

METHODS = ("happo", "dhappo")


@dataclass
class FakeStep:
    obs: np.ndarray
    state: np.ndarray
    action_mask: np.ndarray
    active: np.ndarray
    reward: np.ndarray
    done: np.ndarray


class FakeEnv:
    """BatchedEnv's contract on random data. Agent u is rewarded for sending a task to
    destination 1 + u % (n_dest - 1) when allowed. Some agents have no task in a step, some
    slots are empty (only destination 0 allowed), and masked actions raise."""

    def __init__(self, n_envs=4, n_agents=3, k_pull=4, n_dest=5, obs_dim=7, slots=6, seed=0,
                 p_inactive=0.3):
        self.n_envs, self.n_agents, self.k_pull, self.n_dest = n_envs, n_agents, k_pull, n_dest
        self.obs_dim, self.slots, self.p_inactive = obs_dim, slots, p_inactive
        self.state_dim = n_agents * obs_dim + 1
        self.rng = np.random.default_rng(seed)
        self.best = 1 + np.arange(n_agents) % (n_dest - 1)
        self._rows: list[dict] = []
        self.episode = -1

    def _observe(self, reward, done) -> FakeStep:
        E, U, K, D = self.n_envs, self.n_agents, self.k_pull, self.n_dest
        r = self.rng
        agent_on = r.random((E, U)) > self.p_inactive
        active = agent_on[..., None] & (r.random((E, U, K)) > 0.3)
        mask = r.random((E, U, K, D)) > 0.4
        mask[..., 0] = True
        mask[~active] = False
        mask[~active, 0] = True
        self._mask, self._active = mask, active
        obs = r.normal(size=(E, U, self.obs_dim)).astype(np.float32)
        state = np.concatenate([obs.reshape(E, -1), np.full((E, 1), self.t / self.slots)], 1)
        return FakeStep(obs, state.astype(np.float32), mask, active, reward.astype(np.float32),
                        np.full(E, done))

    def reset(self) -> FakeStep:
        self.t, self.episode = 0, self.episode + 1
        self._ep_reward = np.zeros(self.n_envs)
        return self._observe(np.zeros((self.n_envs, self.n_agents)), False)

    def step(self, actions) -> FakeStep:
        a = np.asarray(actions)
        assert a.shape == (self.n_envs, self.n_agents, self.k_pull)
        chosen_ok = np.take_along_axis(self._mask, a[..., None], -1)[..., 0]
        if not chosen_ok.all():
            raise ValueError("a masked destination was chosen")
        hit = (a == self.best[None, :, None]) & self._active
        reward = hit.sum(-1) / self.k_pull
        self._ep_reward += reward.mean(-1)
        self.t += 1
        if self.t >= self.slots:
            self._rows += [{"env": e, "episode": self.episode, "episode_reward": self._ep_reward[e],
                            "energy_efficiency_bit_per_j": 1.0,
                            "completion_ratio": self._ep_reward[e] / self.slots,
                            "avg_latency_s": 1.0} for e in range(self.n_envs)]
            step = self.reset()
            step.reward, step.done = reward.astype(np.float32), np.full(self.n_envs, True)
            return step
        return self._observe(reward, False)

    def metrics(self) -> pd.DataFrame:
        return pd.DataFrame(self._rows)


def fake_factory(**kw):
    def make(update: int) -> FakeEnv:
        return FakeEnv(seed=1000 + update, **kw)
    return make


@pytest.fixture(scope="module")
def base_params():
    return load_params("params.yaml")


def tiny(base, **extra):
    """A tiny training config for FakeEnv: slots match FakeEnv's 6 per episode."""
    o = {"scenario.slots": 6, "scenario.epoch_slots": 3, "training.n_envs": 4,
         "training.total_env_steps": 4 * 6 * 4, "training.hidden": 16, "training.latent_dim": 4,
         "training.diffusion_steps": 3, "training.minibatch_size": 32, "training.ppo_epochs": 2,
         "training.checkpoint_every_updates": 2, "training.device": "cpu",
         "training.torch_threads": 1, "training.eval_every_updates": 0,   # FakeEnv: no validation
         "training.decision": "slot"}               # FakeEnv has no slot snapshot to decide on
    o.update(extra)
    return with_overrides(base, o)


def runner_and_rollout(params, method, **env_kw):
    r = Runner(method, params, seed=0, make_env=fake_factory(**env_kw))
    ro, _ = r.collect()
    return r, ro


# --- the first epoch's ratio -----------------------------------------------------------------
@pytest.mark.parametrize("method, credit", [("happo", "team"), ("dhappo", "team"),
                                            ("happo", "agent"), ("dhappo", "agent")])
def test_first_minibatch_ratio_is_exactly_one(base_params, method, credit):
    """Before any step, the update re-evaluates each policy on the stored noise: ratio == 1."""
    params = tiny(base_params, **{"training.n_envs": 16, "training.credit": credit})
    r, ro = runner_and_rollout(params, method, n_envs=16)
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
    torch.testing.assert_close(chunked[0], whole[0], rtol=0, atol=1e-6)
    if method == "dhappo":
        torch.testing.assert_close(chunked[1], whole[1], rtol=0, atol=1e-6)
    else:
        assert chunked[1] is None and whole[1] is None


@pytest.mark.parametrize("method", METHODS)
def test_rollout_log_probs_match_update_evaluation(base_params, method):
    """The logits the rollout sampled from are those the update evaluates (same stored noise),
    up to float rounding of a different batch size."""
    params = tiny(base_params)
    r, ro = runner_and_rollout(params, method)
    for u, actor in enumerate(r.algo.actors):
        b = AgentBatch.of(ro, u)
        again = (r.algo.evaluate(u, b)[0] * b.active).sum(-1)
        with torch.no_grad():   # per step, as in the rollout
            rows = []
            for t in range(ro.obs.shape[0]):
                out = actor(ro.obs[t, :, u], ro.noise[t, :, u])
                lp, _ = log_prob_and_entropy(out.logits, ro.allowed[t, :, u], ro.actions[t, :, u],
                                             ro.active[t, :, u].float())
                rows.append(lp)
        stepwise = torch.cat(rows)[b.idx]
        torch.testing.assert_close(stepwise, again, rtol=1e-5, atol=1e-5)


def test_diffusion_noise_is_what_makes_samples_differ(base_params):
    torch.manual_seed(0)
    actor = DiffusionActor(7, 4, 5, 16, "tanh", 4, 3)
    obs = torch.randn(3, 7)
    z1, z2 = torch.randn(3, 4), torch.randn(3, 4)
    assert torch.equal(actor(obs, z1).logits, actor(obs, z1).logits)
    assert not torch.allclose(actor(obs, z1).logits, actor(obs, z2).logits)


# --- the compound factor --------------------------------------------------------------------
@pytest.mark.parametrize("method, aggregation", [("happo", "prod"), ("dhappo", "prod"),
                                                 ("happo", "mean")])
def test_factor_is_product_of_previously_updated_agents_ratios(base_params, method, aggregation):
    params = tiny(base_params, **{"training.action_aggregation": aggregation})
    r, ro = runner_and_rollout(params, method)
    before = copy.deepcopy(r.algo.actors)
    r.algo.trace = []
    r.algo.update(ro, r.rng, r.gen)
    order = [agent for agent, _ in r.algo.trace]
    assert sorted(order) == list(range(len(r.algo.actors)))
    n = ro.dones.numel()                    # samples: (step, env) pairs
    expected = torch.ones(n)
    for agent, factor in r.algo.trace:
        torch.testing.assert_close(factor, expected, rtol=1e-5, atol=1e-6)
        b = AgentBatch.of(ro, agent)   # direct: new / old probability of this agent's actions
        with torch.no_grad():
            old = slot_log_prob_and_entropy(before[agent](b.obs, b.noise).logits, b.allowed,
                                            b.actions)[0]
            new = slot_log_prob_and_entropy(r.algo.actors[agent](b.obs, b.noise).logits,
                                            b.allowed, b.actions)[0]
        slot_ratio = torch.exp(new - old)
        ratio = torch.ones(n)
        if aggregation == "prod":      # the joint action's ratio: product over active slots
            ratio[b.idx] = torch.where(b.active > 0, slot_ratio, 1.0).prod(-1)
        else:
            ratio[b.idx] = (slot_ratio * b.active).sum(-1) / b.active.sum(-1)
        expected = expected * ratio
    assert not torch.allclose(expected, torch.ones(n))   # the agents did move


def test_agent_order_is_fresh_every_update(base_params):
    params = tiny(base_params, **{"scenario.n_uavs": 4})
    r, _ = runner_and_rollout(params, "happo", n_agents=4)
    orders = set()
    for _ in range(6):
        ro, _ = r.collect()
        r.algo.trace = []
        r.algo.update(ro, r.rng, r.gen)
        orders.add(tuple(a for a, _ in r.algo.trace))
    assert len(orders) > 1


def test_next_factor_leaves_inactive_samples_alone():
    f = torch.tensor([1.0, 2.0, 3.0, 4.0])
    out = next_factor(f, torch.tensor([1, 3]), torch.tensor([1.0, 1.5]))
    torch.testing.assert_close(out, torch.tensor([1.0, 2.0, 3.0, 6.0]))
    assert torch.equal(f, torch.tensor([1.0, 2.0, 3.0, 4.0]))


def test_agent_ratio_aggregates_active_slots_only():
    new = torch.tensor([[0.1, 0.2, 5.0], [0.0, -0.3, 9.0]])
    old = torch.zeros(2, 3)
    active = torch.tensor([[1.0, 1.0, 0.0], [0.0, 1.0, 0.0]])
    prod = agent_ratio(new, old, active, "prod")
    torch.testing.assert_close(prod, torch.exp(torch.tensor([0.3, -0.3])))
    mean = agent_ratio(new, old, active, "mean")
    want = torch.tensor([(np.exp(0.1) + np.exp(0.2)) / 2, np.exp(-0.3)], dtype=torch.float32)
    torch.testing.assert_close(mean, want)


def test_one_agent_happo_is_ppo(base_params):
    """With one agent the factor stays 1 and the loss is PPO's clipped surrogate."""
    params = tiny(base_params, **{"scenario.n_uavs": 1})
    r, ro = runner_and_rollout(params, "happo", n_agents=1)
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


def test_inactive_slots_and_agents_contribute_nothing(base_params):
    """Garbage where nothing was decided (inactive agents' observations, actions in empty
    slots) leaves the whole update unchanged."""
    params = tiny(base_params)
    r, ro = runner_and_rollout(params, "dhappo")
    assert (~ro.active.any(-1)).any() and (~ro.active).any()
    r2, ro2 = runner_and_rollout(params, "dhappo")          # the same, from the same seed
    idle_agent = ~ro2.active.any(-1)                       # (T, E, U)
    ro2.obs[idle_agent] = 1e3 * torch.randn_like(ro2.obs[idle_agent])
    ro2.noise[idle_agent] = torch.randn_like(ro2.noise[idle_agent])
    ro2.actions[~ro2.active] = (ro2.actions[~ro2.active] + 1) % params.scenario.n_dest
    ro2.allowed.transpose(-1, -2)[~ro2.active] = True      # any destination in an empty slot
    for u in range(ro.obs.shape[2]):
        assert len(AgentBatch.of(ro, u)) == int(ro.active[:, :, u].any(-1).sum())
    info1 = r.algo.update(ro, r.rng, r.gen)
    info2 = r2.algo.update(ro2, r2.rng, r2.gen)
    assert info1 == info2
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


def hand_rollout(per_agent: bool) -> "Rollout":
    """One env, two agents, one slot of two per-task decisions (sub-steps), every value 0.
    Agent 0's tasks earn 1 then 2, agent 1's 0 then 3."""
    from lain.marl.buffer import Rollout
    ro = Rollout.empty(2, 1, 2, 3, 4, 1, 2, 0, per_agent=per_agent)
    own = torch.tensor([[[1.0, 0.0]], [[2.0, 3.0]]])                       # (T, E, U)
    ro.rewards[:] = own if per_agent else own.mean(-1)
    ro.dones[1] = True
    ro.slot_end[:] = torch.tensor([False, True])
    return ro


@pytest.mark.parametrize("credit", ["team", "agent"])
def test_advantages_credit_each_agent_with_its_own_reward(base_params, credit):
    """training.credit: 'agent' gives each agent the GAE of its own rewards, 'team' one GAE of
    their mean; substep_gamma 0.5 and lambda 1 carry half of the slot's second reward back."""
    params = tiny(base_params, **{"training.credit": credit, "training.substep_gamma": 0.5,
                                  "training.gae_lambda": 1.0})
    r = Runner("happo", params, seed=0, make_env=fake_factory(n_agents=2))
    adv, returns, _ = r.algo.advantages(hand_rollout(credit == "agent"))
    if credit == "agent":   # agent 0: 1 + .5 * 2, 2; agent 1: 0 + .5 * 3, 3
        want = torch.tensor([[[2.0, 1.5]], [[2.0, 3.0]]])
    else:                   # the mean: .5 + .5 * 2.5, 2.5
        want = torch.tensor([[1.75], [2.5]])
    torch.testing.assert_close(adv, want)
    torch.testing.assert_close(returns, want)            # every value was 0


def test_agent_credit_gives_the_critic_a_value_per_agent(base_params):
    """With credit 'agent' the rollout stores each agent's own reward (the team's is their
    mean, same seed, same actions) and a value per agent, and the critic learns each agent's
    own return: on FakeEnv agent u earns only when it hits its own best destination."""
    team = Runner("happo", tiny(base_params, **{"training.credit": "team"}), seed=0,
                  make_env=fake_factory())
    agent = Runner("happo", tiny(base_params, **{"training.credit": "agent"}), seed=0,
                   make_env=fake_factory())
    ro_t, _ = team.collect()
    ro_a, _ = agent.collect()
    T, E, U = ro_a.active.shape[:3]
    assert ro_a.per_agent and not ro_t.per_agent
    assert ro_a.rewards.shape == (T, E, U) and ro_a.values.shape == (T + 1, E, U)
    assert torch.equal(ro_a.actions, ro_t.actions)
    torch.testing.assert_close(ro_a.rewards.mean(-1), ro_t.rewards)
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
    full = train(method, params, 3, tmp_path / "full", progress=False, make_env=fake_factory())
    again = train(method, params, 3, tmp_path / "again", progress=False, make_env=fake_factory())
    pd.testing.assert_frame_equal(full.curve(), again.curve())
    assert full.updates == 4 and len(full.curve()) == 4

    # interrupted during update 3 (after the checkpoint of update 2), then resumed
    def flaky(update):
        if update == 3 and not flaky.fired:
            flaky.fired = True
            raise KeyboardInterrupt
        return fake_factory()(update)
    flaky.fired = False
    with pytest.raises(KeyboardInterrupt):
        train(method, params, 3, tmp_path / "cut", progress=False, make_env=flaky)
    assert len(pd.read_csv(tmp_path / "cut" / "curve.csv")) == 3
    resumed = train(method, params, 3, tmp_path / "cut", progress=False, make_env=flaky)
    pd.testing.assert_frame_equal(full.curve(), resumed.curve())
    for a, b in zip(weights(full.checkpoint), weights(resumed.checkpoint)):
        for k in a:
            assert torch.equal(a[k], b[k]), k


def test_different_seed_different_curve(base_params, tmp_path):
    params = tiny(base_params, **{"training.total_env_steps": 48})
    a = train("happo", params, 1, tmp_path / "a", progress=False, make_env=fake_factory())
    b = train("happo", params, 2, tmp_path / "b", progress=False, make_env=fake_factory())
    assert not a.curve()["policy_loss"].equals(b.curve()["policy_loss"])


def test_longer_budget_continues_a_finished_run(base_params, tmp_path):
    short = tiny(base_params, **{"training.total_env_steps": 48})
    train("happo", short, 0, tmp_path / "r", progress=False, make_env=fake_factory())
    res = train("happo", tiny(base_params), 0, tmp_path / "r", progress=False,
                make_env=fake_factory())
    ref = train("happo", tiny(base_params), 0, tmp_path / "ref", progress=False,
                make_env=fake_factory())
    pd.testing.assert_frame_equal(res.curve(), ref.curve())


def test_unreadable_checkpoint_is_an_error_not_a_restart(base_params, tmp_path):
    (tmp_path / "checkpoint.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        train("happo", tiny(base_params), 0, tmp_path, progress=False, make_env=fake_factory())


@pytest.mark.parametrize("change, key", [
    ({"training.hidden": 8}, "training.hidden"),
    ({"training.clip": 0.1}, "training.clip"),
    ({"scenario.k_pull": 5}, "scenario.k_pull"),
])
def test_checkpoint_of_another_run_is_refused(base_params, tmp_path, change, key):
    params = tiny(base_params, **{"training.total_env_steps": 24})
    train("happo", params, 0, tmp_path, progress=False, make_env=fake_factory())
    with pytest.raises(CheckpointError, match=key.replace(".", r"\.")):
        train("happo", with_overrides(params, change), 0, tmp_path, progress=False,
              make_env=fake_factory())
    with pytest.raises(CheckpointError, match="method"):
        train("dhappo", params, 0, tmp_path, progress=False, make_env=fake_factory())
    with pytest.raises(CheckpointError, match="seed"):
        train("happo", params, 1, tmp_path, progress=False, make_env=fake_factory())


def test_interrupted_save_keeps_the_previous_checkpoint(base_params, tmp_path, monkeypatch):
    params = tiny(base_params, **{"training.total_env_steps": 24})
    res = train("happo", params, 0, tmp_path, progress=False, make_env=fake_factory())
    good = res.checkpoint.read_bytes()

    def broken_save(obj, f, *a, **k):
        f.write(b"half a checkpoint")
        raise KeyboardInterrupt
    monkeypatch.setattr(torch, "save", broken_save)
    with pytest.raises(KeyboardInterrupt):
        train("happo", tiny(base_params, **{"training.total_env_steps": 48}), 0, tmp_path,
              progress=False, make_env=fake_factory())
    assert res.checkpoint.read_bytes() == good


# --- policies for evaluation -----------------------------------------------------------------
@pytest.mark.parametrize("method", METHODS)
def test_checkpoint_loads_as_an_offloader(base_params, tmp_path, method):
    params = tiny(base_params, **{"training.total_env_steps": 24})
    res = train(method, params, 0, tmp_path, progress=False, make_env=fake_factory())
    policy = load_policy(res.checkpoint)
    env = FakeEnv(seed=7)
    step = env.reset()
    for _ in range(env.slots):
        actions = policy(env, step)
        assert actions.shape == (env.n_envs, env.n_agents, env.k_pull)
        assert np.array_equal(actions, policy(env, step))          # deterministic
        step = env.step(actions)                                    # raises if masked
    sampler = load_policy(res.checkpoint, deterministic=False, seed=1)
    sampler(env, step)
    with pytest.raises(CheckpointError, match="k_pull 4 \\(trained\\) vs 5"):
        policy(FakeEnv(k_pull=5), FakeEnv(k_pull=5).reset())


def test_load_policy_refuses_garbage(tmp_path):
    (tmp_path / "x.pt").write_bytes(b"\x00" * 10)
    with pytest.raises(CheckpointError):
        load_policy(tmp_path / "x.pt")


# --- the diffusion actor ---------------------------------------------------------------------
def test_gradients_flow_through_the_denoising_chain():
    torch.manual_seed(0)
    actor = DiffusionActor(7, 4, 5, 16, "tanh", 4, 3)
    out = actor(torch.randn(10, 7), torch.randn(10, 4))
    out.logits.sum().backward()
    for name in ("encoder", "d_z", "d_cond", "d_hidden", "d_out", "time_mlp", "decoder"):
        grads = [p.grad for n, p in actor.named_parameters() if n.startswith(name)]
        assert all(g is not None and g.abs().sum() > 0 for g in grads), name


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
    actor = DiffusionActor(3, 2, 3, 32, "tanh", 4, 5)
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


def test_act_all_deterministic_uses_zero_latent():
    torch.manual_seed(0)
    actors = torch.nn.ModuleList(DiffusionActor(7, 4, 5, 16, "tanh", 4, 3) for _ in range(2))
    obs = torch.randn(3, 2, 7)
    allowed = torch.ones(3, 2, 5, 4, dtype=torch.bool)
    a1, n1 = act_all(actors, obs, allowed, None, deterministic=True)
    assert torch.equal(n1, torch.zeros(3, 2, 4))
    want = actors[1](obs[:, 1], torch.zeros(3, 4)).logits.argmax(1)
    assert torch.equal(a1[:, 1], want)


SLOTS = (slice(0, 4), slice(2, 6), slice(3, 7))   # where a slot's (present, size, slack) are
DEST = slice(1, 7)                                  # 3 destinations x 2 features


@pytest.mark.parametrize("make", [lambda: MLPActor(7, 4, 5, 16, "tanh"),
                                  lambda: DiffusionActor(7, 4, 5, 16, "selu", 3, 3),
                                  lambda: MLPActor(7, 4, 5, 16, "relu", SLOTS),
                                  lambda: DiffusionActor(7, 4, 5, 16, "tanh", 3, 3, SLOTS),
                                  lambda: MLPActor(7, 1, 3, 16, "tanh", dest=DEST),
                                  lambda: DiffusionActor(7, 1, 3, 16, "relu", 3, 3, dest=DEST)])
def test_stacked_actors_equal_each_actor_on_its_own(make):
    """Acting batches the agents' actors (one matmul per layer for all agents): the same
    logits as each actor on its own observation, and a snapshot, not a live view."""
    torch.manual_seed(0)
    actors = torch.nn.ModuleList(make() for _ in range(3))
    obs, noise = torch.randn(6, 3, 7), torch.randn(6, 3, actors[0].noise_dim)
    stacked = StackedActors(actors)
    want = torch.stack([a(obs[:, u], noise[:, u]).logits for u, a in enumerate(actors)], 1)
    torch.testing.assert_close(stacked.logits(obs, noise), want, rtol=1e-5, atol=1e-6)
    before = stacked.logits(obs, noise)
    with torch.no_grad():
        for p in actors.parameters():
            p.add_(1.0)
    assert torch.equal(stacked.logits(obs, noise), before)


def test_mlp_actor_starts_near_uniform():
    actor = MLPActor(7, 4, 5, 16, "relu")
    p = masked_probs(actor(torch.randn(10, 7)).logits, torch.ones(10, 5, 4))
    assert (p - 0.2).abs().max() < 0.05


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the CPU-only machine's message")
def test_cuda_asked_without_cuda_is_a_clear_error(base_params, tmp_path):
    with pytest.raises(RuntimeError, match="CUDA is not available"):
        train("happo", tiny(base_params, **{"training.device": "cuda"}), 0, tmp_path,
              progress=False, make_env=fake_factory())
    res = train("happo", tiny(base_params, **{"training.device": "auto",
                                              "training.total_env_steps": 24}),
                0, tmp_path / "auto", progress=False, make_env=fake_factory())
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


def test_shared_head_applies_one_mapping_to_every_slot():
    """The shared head: every slot's logits are the same mapping of the actor's features and
    that slot's own task features (present, size, slack, position), checked by hand."""
    torch.manual_seed(0)
    actor = MLPActor(7, 4, 5, 16, "tanh", SLOTS)
    obs = torch.randn(3, 7)
    base = actor(obs).logits                                   # (3, 5, 4)
    assert base.shape == (3, 5, 4)
    head = actor.obs_head
    h = actor.body(obs)
    f = head.slot_features(obs)                                # (3, 4, 4)
    for k in range(4):   # by hand: W_2 act(W_h h + W_f f_k + b_1) + b_2
        z = head.act(head.h_in(h) + f[:, k] @ head.f_in.weight.t())
        torch.testing.assert_close(base[:, :, k], head.out(z))


def test_dest_head_scores_every_destination_with_one_mapping():
    """The per-task decision's head: destination d's logit is the same mapping of the actor's
    features and d's own row of the observation, checked by hand; one logit per destination."""
    torch.manual_seed(0)
    actor = MLPActor(7, 1, 3, 16, "tanh", dest=DEST)
    obs = torch.randn(4, 7)
    logits = actor(obs).logits                                 # (4, 3, 1)
    assert logits.shape == (4, 3, 1)
    head, h = actor.obs_head, actor.body(obs)
    rows = obs[:, DEST].view(4, 3, 2)                          # 3 destinations x 2 features
    for d in range(3):   # by hand: w_2 . act(W_h h + W_g g_d + b_1) + b_2
        z = head.act(head.h_in(h) + rows[:, d] @ head.f_in.weight.t())
        torch.testing.assert_close(logits[:, d], head.out(z))
    with pytest.raises(ValueError, match="k_pull 1"):
        MLPActor(7, 2, 3, 16, "tanh", dest=DEST)


# --- one policy over several scenarios (experiments.policy_per: uav_count) --------------------
def test_a_run_over_several_scenarios_takes_them_in_turn(base_params):
    from lain.experiments import policy_of, policy_settings, training_scenarios
    from lain.marl.train import default_env_factory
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
    train("happo", params, 0, tmp_path, progress=False, make_env=fake_factory(), scenarios=mix)
    with pytest.raises(CheckpointError, match="training_scenarios"):
        train("happo", params, 0, tmp_path, progress=False, make_env=fake_factory())
    res = train("happo", with_overrides(params, {"training.total_env_steps": 48}), 0, tmp_path,
                progress=False, make_env=fake_factory(), scenarios=mix)      # the same run
    assert res.updates == 2


def test_unknown_trained_setting_names_the_allowed_ones(base_params):
    from lain.config import ConfigError
    from lain.experiments import policy_settings
    with pytest.raises(ConfigError, match="'fig6_0.3' is not a trained setting.*allowed: "
                                          "default, fig5_2, fig5_4, fig5_8, fig5_10"):
        policy_settings(base_params, "fig6_0.3")
