"""training.latent_share: which decisions one diffusion latent z_K serves (decision, agent, team),
and the evaluation with latents drawn from the prior (load_policy(latent="sampled")).

The draws are checked number by number; the rollouts on a small real scenario (per-task
decisions, the default design), where the sub-steps of a slot are the decisions a shared latent
serves."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import torch

from lain.config import ConfigError, load_params, with_overrides
from lain.env import BatchedEnv
from lain.marl import load_policy, train
from lain.marl.acting import Acting, decide_tasks
from lain.marl.actors import draw_latents
from lain.marl.checkpoint import read_checkpoint
from lain.marl.fast import slot_draws
from lain.marl.happo import Sizes
from lain.marl.train import Runner, default_env_factory

SMALL = {"scenario.n_uavs": 4, "scenario.slots": 8, "scenario.epoch_slots": 4,
         "scenario.k_pull": 6, "training.n_envs": 2, "training.hidden": 16,
         "training.latent_dim": 4, "training.diffusion_steps": 3, "training.decision": "task",
         "training.observation": "paper", "training.minibatch_size": 256,
         "training.ppo_epochs": 2, "training.checkpoint_every_updates": 1,
         "training.eval_every_updates": 0, "training.torch_threads": 1}


@pytest.fixture(scope="module")
def params():
    return load_params("params.yaml")


def small(params, share, **extra):
    return with_overrides(params, {**SMALL, "training.latent_share": share, **extra})


# --- the draws --------------------------------------------------------------------------------
def test_a_latent_per_decision_is_the_plain_draw():
    g1, g2 = torch.Generator().manual_seed(4), torch.Generator().manual_seed(4)
    torch.testing.assert_close(draw_latents(g1, 3, 2, 5, 4, "decision"),
                               torch.randn(3, 2, 5, 4, generator=g2), rtol=0, atol=0)


def test_a_latent_per_agent_serves_its_slot_and_only_its_agent():
    g1, g2 = torch.Generator().manual_seed(4), torch.Generator().manual_seed(4)
    z = draw_latents(g1, 3, 2, 5, 4, "agent")
    one = torch.randn(1, 2, 5, 4, generator=g2)
    assert z.shape == (3, 2, 5, 4)
    for j in range(3):                                       # every sub-step: the same latent
        torch.testing.assert_close(z[j], one[0], rtol=0, atol=0)
    assert not torch.equal(z[:, :, 0], z[:, :, 1])          # another agent: another latent
    assert not torch.equal(z[:, 0], z[:, 1])                # another env: another latent
    # the generator moved by the one draw only
    torch.testing.assert_close(torch.rand(3, generator=g1), torch.rand(3, generator=g2))


def test_a_team_latent_serves_every_agent_of_the_slot():
    z = draw_latents(torch.Generator().manual_seed(4), 3, 2, 5, 4, "team")
    assert torch.equal(z, z[:1, :, :1].expand_as(z))
    assert not torch.equal(z[:, 0], z[:, 1])


def test_an_unknown_share_is_refused():
    with pytest.raises(ValueError, match="latent_share: must be one of"):
        draw_latents(None, 1, 1, 1, 4, "slot")


def test_the_config_names_the_key_and_the_choices(params):
    with pytest.raises(ConfigError, match="latent_share"):
        with_overrides(params, {"training.latent_share": "episode"})


def test_the_papers_inference_draws_the_latent_and_no_uniform():
    g1, g2 = torch.Generator().manual_seed(9), torch.Generator().manual_seed(9)
    noise, u = slot_draws(g1, 4, 2, 3, 8, deterministic=True, latent_share="agent",
                          sample_latent=True)
    np.testing.assert_array_equal(noise, draw_latents(g2, 4, 2, 3, 8, "agent").numpy())
    assert not u.any()
    zero, _ = slot_draws(g1, 4, 2, 3, 8, deterministic=True, latent_share="agent")
    assert not zero.any()                                     # the mode z_K = 0 by default


def test_a_checkpoint_from_before_the_setting_shares_per_decision():
    fields = {f: 1 for f in ("n_agents", "obs_dim", "state_dim", "k_pull", "n_dest", "hidden",
                             "latent_dim", "diffusion_steps")}
    assert Sizes(method="dhappo", activation="tanh", **fields).latent_share == "decision"


# --- rollouts -----------------------------------------------------------------------------------
def _slots(ro):
    """The rollout's steps split into slots: lists of step indices."""
    ends = np.flatnonzero(ro.slot_end.numpy())
    return [list(range(a + 1, b + 1)) for a, b in zip(np.r_[-1, ends[:-1]], ends)]


@pytest.mark.parametrize("share", ["decision", "agent", "team"])
def test_a_rollout_stores_the_latent_each_decision_was_drawn_with(params, share):
    ro = Runner("dhappo", small(params, share), 0).collect()[0]
    slots = [s for s in _slots(ro) if len(s) > 1]      # slots of several decisions
    assert len(slots) > 2
    for steps in slots:
        z = ro.noise[steps]                                  # (J, E, U, noise_dim)
        same_in_slot = torch.equal(z, z[:1].expand_as(z))
        same_for_team = torch.equal(z, z[:, :, :1].expand_as(z))
        assert same_in_slot == (share != "decision")
        assert same_for_team == (share == "team")
    assert not torch.equal(ro.noise[slots[0][0]], ro.noise[slots[1][0]])   # a new slot, a new one


@pytest.mark.parametrize("share", ["agent", "team"])
def test_a_shared_latent_rollout_is_the_reference_rollout(params, share):
    """The compiled fast path and the torch reference decide from the same shared draws."""
    def rollout(fast):
        runner = Runner("dhappo", small(params, share), 3)
        runner.algo.fast_acting = fast
        return runner.collect()[0]
    ref, fast = rollout(False), rollout(True)
    for name in ("obs", "allowed", "actions", "noise", "rewards"):
        assert torch.equal(getattr(ref, name), getattr(fast, name)), name


@pytest.mark.parametrize("share", ["agent", "team"])
def test_the_first_ratio_is_exactly_one_with_a_shared_latent(params, share):
    runner = Runner("dhappo", small(params, share), 0)
    info = runner.algo.update(runner.collect()[0], runner.rng, runner.gen)
    assert info["first_ratio_dev"] == 0.0


def test_a_resumed_shared_latent_run_is_the_uninterrupted_run(params, tmp_path):
    p = small(params, "agent", **{"training.total_env_steps": 3 * 8 * 2})   # 3 updates
    full = train("dhappo", p, 1, tmp_path / "full", progress=False)

    def cut_at_2(update, make=default_env_factory(p, 1)):
        if update == 2:
            raise KeyboardInterrupt
        return make(update)
    with pytest.raises(KeyboardInterrupt):
        train("dhappo", p, 1, tmp_path / "cut", progress=False, make_env=cut_at_2,
              foreign="restart")
    assert read_checkpoint(tmp_path / "cut" / "checkpoint.pt")["update"] == 2
    resumed = train("dhappo", p, 1, tmp_path / "cut", progress=False, foreign="restart")
    pd.testing.assert_frame_equal(full.curve(), resumed.curve())
    a, b = (read_checkpoint(r.checkpoint)["algo"]["actors"] for r in (full, resumed))
    for x, y in zip(a, b, strict=True):
        for k in x:
            assert torch.equal(x[k], y[k]), k


# --- evaluation with drawn latents --------------------------------------------------------------
@pytest.fixture(scope="module")
def checkpoint(params, tmp_path_factory):
    p = small(params, "agent", **{"training.total_env_steps": 8 * 2})
    return p, train("dhappo", p, 0, tmp_path_factory.mktemp("ck"), progress=False).checkpoint


def test_the_sampled_latent_policy_decodes_drawn_latents_to_argmax(checkpoint):
    """latent='sampled' plays argmax under latents drawn from the prior, shared as trained:
    the same as deciding the slot deterministically from those draws."""
    p, path = checkpoint
    policy = load_policy(path, latent="sampled", seed=5)
    env = BatchedEnv(p.scenario, 2, 7, assigner=p.scenario.assigner)
    env.reset()
    got = policy(env, None)
    again = decide_tasks(Acting(policy.actors, latent_share="agent"), "paper", env,
                         torch.Generator().manual_seed(5), deterministic=True,
                         sample_latent=True)
    np.testing.assert_array_equal(got, again["slot"])
    assert again["noise"].any()
    mode = decide_tasks(Acting(policy.actors), "paper", env, None, deterministic=True)
    assert not mode["noise"].any()


def test_an_unknown_latent_mode_is_refused(checkpoint):
    with pytest.raises(ValueError, match="latent: must be one of"):
        load_policy(checkpoint[1], latent="mean")
