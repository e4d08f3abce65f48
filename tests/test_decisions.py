"""Per-task decisions in sub-steps (lain.decisions): the admission
order, what a decision sees, masks, and the learners' mechanics on that decision."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from lain.channel import dbm_to_w, ground_gain, spectral_efficiency
from lain.config import load_params, with_overrides
from lain.decisions import DEST_FEATURES, SlotDecisions, decide_slot, decision_layout
from lain.env import BatchedEnv

WHOLE_REGION = [dict(x=500.0, y=500.0, radius=800.0, backlog=6, arrival_rate=0.0)]


@pytest.fixture(scope="module")
def params():
    return load_params("params.yaml")


def small(params, **extra):
    o = {"scenario.slots": 8, "scenario.epoch_slots": 4, "scenario.k_pull": 6, **extra}
    return with_overrides(params, o).scenario


def dest_row(obs, layout, d):
    """Destination d's named features in one decision's observation."""
    F = len(DEST_FEATURES)
    row = obs[layout["dest"]][d * F:(d + 1) * F]
    return dict(zip(DEST_FEATURES, row))


def test_a_node_takes_every_uavs_first_task_before_any_second(params):
    """Admission order at a node: (task slot, UAV index). Two UAVs send both their tasks to
    TBS 0; with a near-infinite band the uploads take no time, so t_cp is the FIFO compute
    order: u0's first, u1's first, u0's second, u1's second."""
    sc = small(params, **{"scenario.n_uavs": 2, "scenario.k_pull": 2, "scenario.areas": WHOLE_REGION,
                          "scenario.channel.bandwidth_hz": 1e15,
                          "scenario.task.deadline_slots_min": 4,
                          "scenario.task.deadline_slots_max": 4})
    env = BatchedEnv(sc, n_envs=1, seed=0, assigner="nearest", ledger=True)
    step = env.reset()
    assert step.active.all()
    env.step(np.full(step.active.shape, 2))               # action 2 = TBS 0 for both UAVs
    for _ in range(sc.slots - 1):
        env.step(np.zeros(step.active.shape, int))
    led = env.ledger()
    first = led[led.dispatch_s == 0.0].sort_values("task_id")
    assert (first.status == "succeeded").all() and (first.destination == "tbs0").all()
    turn = {(d, k): i for d in ("uav0", "uav1") for k, i in
            enumerate(first[first.dispatcher == d].task_id)}
    by_tcp = first.sort_values("t_cp_s").task_id.tolist()
    assert by_tcp == [turn["uav0", 0], turn["uav1", 0], turn["uav0", 1], turn["uav1", 1]]
    serve = first.set_index("task_id").size_bits * sc.task.cycles_per_bit / sc.cpu.tbs_hz
    np.testing.assert_allclose(first.sort_values("t_cp_s").t_cp_s,
                               np.cumsum(serve[by_tcp].to_numpy()), rtol=1e-6)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), n_uavs=st.integers(1, 6), k_pull=st.integers(1, 10),
       bandwidth=st.sampled_from([2e6, 1e7, 1.8e7]))
def test_what_the_decisions_admit_the_env_admits(params, seed, n_uavs, k_pull, bandwidth):
    """Random choices decided in sub-steps: SlotDecisions' admission of every task equals the
    env's (the reward with alpha = 0 is gamma per admitted task, 0 otherwise)."""
    sc = small(params, **{"scenario.n_uavs": n_uavs, "scenario.k_pull": k_pull,
                          "scenario.channel.bandwidth_hz": bandwidth,
                          "scenario.reward.alpha": 0.0})
    env = BatchedEnv(sc, n_envs=2, seed=seed)
    step = env.reset()
    rng = np.random.default_rng(seed)
    for _ in range(sc.slots):
        d = SlotDecisions(env)
        actions = np.zeros(step.active.shape, np.int64)
        admitted = np.zeros(step.active.shape, bool)
        for j in range(d.n_substeps):
            obs, allowed, active = d.observe(j)
            assert allowed[..., 0].all() and not allowed[~active][:, 1:].any()
            c = np.where(active, (rng.random(allowed.shape) * allowed).argmax(-1), 0)
            admitted[:, :, j] = d.admit(j, c)
            actions[:, :, j] = c
        step = env.step(actions)
        np.testing.assert_array_equal(step.task_reward == sc.reward.gamma, admitted)


def test_a_decision_sees_the_admissions_before_it(params):
    """One UAV, two tasks: once the first is admitted at TBS 0, the second's row for TBS 0
    shows the queue it left (wait = its compute) and the band shared by two uploads; its
    local row is unchanged. By hand, from the env's own formulas."""
    sc = small(params, **{"scenario.n_uavs": 1, "scenario.k_pull": 2,
                          "scenario.areas": WHOLE_REGION,
                          "scenario.task.deadline_slots_min": 4,
                          "scenario.task.deadline_slots_max": 4})
    env = BatchedEnv(sc, n_envs=1, seed=1, assigner="nearest")
    env.reset()
    d = SlotDecisions(env)
    L = decision_layout(env.n_dest, 1)
    v = env.slot_view()
    bits = v.bits[0, 0]
    tbs = sc.tbs[0]
    pos = env.pos[0, 0]
    dist = np.sqrt((pos[0] - tbs.x) ** 2 + (pos[1] - tbs.y) ** 2 + (30.0 - tbs.height) ** 2)
    rate = sc.channel.bandwidth_hz * spectral_efficiency(0.5, ground_gain(dist, -50.0),
                                                         dbm_to_w(-114.0))
    serve = bits * sc.task.cycles_per_bit / sc.cpu.tbs_hz
    obs0, _, _ = d.observe(0)
    before = dest_row(obs0[0, 0], L, 1)                      # action 1 = TBS 0 (one UAV)
    assert before["wait"] == 0.0 and before["admissible"] == 1.0 and before["is_tbs"] == 1.0
    assert before["upload"] == pytest.approx(bits[0] / rate, rel=1e-5)
    assert d.admit(0, np.array([[1]]))[0, 0]
    obs1, _, _ = d.observe(1)
    after = dest_row(obs1[0, 0], L, 1)
    assert after["wait"] == pytest.approx(serve[0], rel=1e-5)
    assert after["upload"] == pytest.approx(2 * bits[1] / rate, rel=1e-5)   # shares with task 0
    assert after["compute"] == pytest.approx(serve[1], rel=1e-5)
    assert after["slack"] == pytest.approx(4.0 - (2 * bits[1] / rate + serve[0] + serve[1]),
                                           rel=1e-5)
    local0, local1 = dest_row(obs0[0, 0], L, 0), dest_row(obs1[0, 0], L, 0)
    assert local0["wait"] == local1["wait"] == 0.0 and local1["upload"] == 0.0
    assert obs1[0, 0, L["substep"]][0] == pytest.approx(0.5)


def test_out_of_range_uavs_are_masked_and_empty_decisions_allow_only_local(params):
    sc = small(params, **{"scenario.n_uavs": 3, "scenario.uav_range_m": 0.0})
    env = BatchedEnv(sc, n_envs=2, seed=4)
    env.reset()
    d = SlotDecisions(env)
    for j in range(d.n_substeps):
        _, allowed, active = d.observe(j)
        assert not allowed[..., 1:3].any()                   # the other two UAVs: out of range
        assert allowed[active][:, 3:].all()                  # the stations: always
        assert not allowed[~active][:, 1:].any()


def test_decide_slot_plays_a_per_decision_rule(params):
    """decide_slot plays any per-decision rule: 'the admissible destination with the most
    slack' never sends a task to be rejected, and what it dispatches nearly always succeeds
    (late only where no destination was admissible)."""
    sc = small(params, **{"scenario.reward.alpha": 0.0})
    env = BatchedEnv(sc, n_envs=2, seed=3, ledger=True)
    step = env.reset()
    L = decision_layout(env.n_dest, env.n_agents)
    F = len(DEST_FEATURES)
    slack, admissible = DEST_FEATURES.index("slack"), DEST_FEATURES.index("admissible")

    def most_slack(j, obs, allowed, active, decisions):
        rows = obs[..., L["dest"]].reshape(*obs.shape[:2], env.n_dest, F)
        score = np.where(rows[..., admissible] > 0, rows[..., slack], -np.inf)
        return np.where(np.isfinite(score).any(-1), score.argmax(-1), 0)
    for _ in range(sc.slots):
        step = env.step(decide_slot(env, most_slack))
    led = env.ledger()
    dispatched = led[led.status.isin(["succeeded", "late", "rejected"])]
    assert not (dispatched.status == "rejected").any()
    assert (dispatched.status == "succeeded").mean() > 0.9


# --- the learners on per-task decisions ------------------------------------------------------
TINY = {"scenario.n_uavs": 2, "scenario.k_pull": 4, "scenario.slots": 6,
        "scenario.epoch_slots": 3, "training.n_envs": 2,
        "training.total_env_steps": 2 * 6 * 3, "training.hidden": 16, "training.latent_dim": 4,
        "training.diffusion_steps": 2, "training.minibatch_size": 64, "training.ppo_epochs": 2,
        "training.checkpoint_every_updates": 1, "training.eval_every_updates": 1,
        "evaluation.episodes": 2, "training.torch_threads": 1}


def interrupted_then_resumed(method, p, seed, out):
    """A run stopped (KeyboardInterrupt) as its update 2 starts, then run again in `out`."""
    from lain.marl import train
    from lain.marl.train import default_env_factory

    def flaky(update, made=[]):
        if update == 2 and not made:
            made.append(1)
            raise KeyboardInterrupt
        return default_env_factory(p, seed)(update)
    with pytest.raises(KeyboardInterrupt):
        train(method, p, seed, out, progress=False, make_env=flaky)
    return train(method, p, seed, out, progress=False, make_env=flaky)


@pytest.mark.parametrize("method", ["happo", "dhappo"])
def test_task_decisions_first_ratio_is_one_and_resume_is_exact(params, method, tmp_path):
    from lain.marl import train
    from lain.marl.train import Runner
    p = with_overrides(params, TINY)
    r = Runner(method, p, seed=0)
    head = r.algo.actors[0].obs_head                  # each row, then the task's size and slack
    assert head.f_in.in_features == head.n_features + 2
    ro, _ = r.collect()
    assert ro.allowed.shape[-1] == 1 and ro.slot_end.sum() == p.scenario.slots
    assert ro.dones[-1].all() and not ro.dones[:-1].any()
    assert r.algo.update(ro, r.rng, r.gen)["first_ratio_dev"] == 0.0

    full = train(method, p, 5, tmp_path / "full", progress=False)
    curve = full.curve()
    assert curve["update"].tolist() == [0, 1, 2, 3] and curve.env_steps.iloc[0] == 0

    resumed = interrupted_then_resumed(method, p, 5, tmp_path / "cut")
    pd.testing.assert_frame_equal(curve, resumed.curve())
    a = torch.load(full.checkpoint, weights_only=True)["algo"]["actors"]
    b = torch.load(resumed.checkpoint, weights_only=True)["algo"]["actors"]
    for x, y in zip(a, b):
        for k in x:
            assert torch.equal(x[k], y[k]), k


def test_task_decisions_credit_each_agent_with_its_own_task(params):
    """credit 'agent': a sub-step's reward per agent is the Eq. 38 reward of the task that agent
    decided (0 where it decided none); their mean over the agents is the team's reward of the
    same run (same seed: the same actions; the critic does not act)."""
    from lain.marl.train import Runner
    p = with_overrides(params, {**TINY, "scenario.n_uavs": 3})
    rollouts = {c: Runner("happo", with_overrides(p, {"training.credit": c}), seed=0).collect()[0]
                for c in ("team", "agent")}
    team, own = rollouts["team"], rollouts["agent"]
    T, E, U = own.active.shape[:3]
    assert own.rewards.shape == (T, E, U) and own.values.shape == (T + 1, E, U)
    assert torch.equal(own.actions, team.actions)
    torch.testing.assert_close(own.rewards.mean(-1), team.rewards)
    idle = ~own.active[..., 0]
    assert idle.any() and (own.rewards[idle] == 0).all()
    assert (own.rewards[~idle] != 0).any()


def test_the_latent_measure_reads_a_trained_dhappo_run(params, tmp_path):
    """lain.tools.latent on a tiny run: every agent's decisions pooled, the latent's share of
    the randomness between 0 and the whole entropy, the run's last validation beside it."""
    from lain.tools.latent import measure_checkpoint
    p = with_overrides(params, TINY)
    out = measure_checkpoint(p, tmp_path, draws=4)
    assert out["decisions"] > 0 and out["draws"] == 4
    assert out["env_steps"] == p.training.total_env_steps
    assert 0.0 <= out["mutual_information"] <= out["entropy"]
    assert 0.0 <= out["tv_deterministic"] <= 1.0 and 0.0 <= out["argmax_flips"] <= 1.0


def test_a_task_policy_checkpoint_plays_as_an_offloader(params, tmp_path):
    """Its evaluation on the validation episodes is the curve's last validation."""
    from lain.evaluate import evaluate
    from lain.marl import train
    p = with_overrides(params, TINY)
    res = train("happo", p, 0, tmp_path, progress=False)
    ev = p.evaluation
    m = evaluate("happo", p, episodes=ev.episodes, seed=ev.validation_seed,
                 checkpoint=res.checkpoint)
    assert m.completion_ratio.mean() == pytest.approx(res.curve().val_completion_ratio.iloc[-1])


def test_the_paper_observation_holds_the_raw_quantities_by_hand(params):
    """One UAV, two tasks, the paper observation (paper_layout): per destination the link's
    rate alone on its band, the distance, the node's compute queue and uploads admitted so far,
    its CPU speed and kind; the task, the UAV's position and its area's waiting tasks; nothing
    of the env's completion formulas. Then the critic's paper state, by hand too."""
    from lain.decisions import PAPER_DEST_FEATURES, paper_layout, paper_state_layout
    from lain.env import RATE_REF, SIZE_REF
    sc = small(params, **{"scenario.n_uavs": 1, "scenario.k_pull": 2,
                          "scenario.areas": WHOLE_REGION,
                          "scenario.task.deadline_slots_min": 4,
                          "scenario.task.deadline_slots_max": 4})
    env = BatchedEnv(sc, n_envs=1, seed=1, assigner="nearest")
    env.reset()
    d = SlotDecisions(env)
    L, F = paper_layout(env.n_dest, 1), len(PAPER_DEST_FEATURES)
    v = env.slot_view()
    bits, (x, y) = v.bits[0, 0], env.pos[0, 0]
    tbs = sc.tbs[0]
    dist = np.sqrt((x - tbs.x) ** 2 + (y - tbs.y) ** 2 + (30.0 - tbs.height) ** 2)
    rate = sc.channel.bandwidth_hz * spectral_efficiency(0.5, ground_gain(dist, -50.0),
                                                         dbm_to_w(-114.0))
    serve = bits[0] * sc.task.cycles_per_bit / sc.cpu.tbs_hz

    def row(obs, dest):
        return dict(zip(PAPER_DEST_FEATURES, obs[0, 0, L["dest"]][dest * F:(dest + 1) * F]))

    obs0, allowed, active = d.observe_paper(0)
    assert active[0, 0] and allowed[0, 0].all()
    tbs0 = row(obs0, 1)                                   # action 1 = TBS 0 (one UAV)
    assert tbs0["rate"] == pytest.approx(rate / RATE_REF, rel=1e-6)
    assert tbs0["distance"] == pytest.approx(dist / sc.region_m, rel=1e-6)
    assert tbs0["queue"] == 0.0 and tbs0["uploads"] == 0.0 and tbs0["cpu"] == 3.0
    assert tbs0["is_tbs"] == 1.0 and tbs0["usable"] == 1.0
    local = row(obs0, 0)
    assert local["rate"] == local["distance"] == 0.0 and local["cpu"] == 2.0
    assert row(obs0, 3)["cpu"] == 4.0 and row(obs0, 3)["is_abs"] == 1.0
    o = obs0[0, 0]
    np.testing.assert_allclose(o[L["task"]], [1.0, bits[0] / SIZE_REF, 1.0], rtol=1e-6)
    np.testing.assert_allclose(o[L["position"]], [x / sc.region_m, y / sc.region_m], rtol=1e-6)
    assert o[L["area_waiting"]][0] == pytest.approx(v.area_waiting[0, 0] / 2)
    state = d.state_paper(0)
    S = paper_state_layout(env.n_nodes, env.n_dest, 1)
    assert state.shape == (1, S["time"].stop)
    np.testing.assert_allclose(state[0, S["node_cpu"]], [2.0, 3.0, 3.0, 4.0])
    assert d.admit(0, np.array([[1]]))[0, 0]               # task 0 to TBS 0: admitted
    obs1, _, _ = d.observe_paper(1)
    after = row(obs1, 1)
    assert after["queue"] == pytest.approx(serve, rel=1e-5)   # W / tau, tau = 1 s
    assert after["uploads"] == pytest.approx(1 / 2)           # one upload admitted / k_pull
    assert after["rate"] == tbs0["rate"] and row(obs1, 0)["queue"] == 0.0
    state1 = d.state_paper(1)
    assert state1[0, S["node_queue"]][1] == pytest.approx(serve, rel=1e-5)
    assert state1[0, S["node_uploads"]][1] == pytest.approx(0.5)
    assert state1[0, S["substep"]][0] == pytest.approx(0.5)
    # no derived quantity: the upload time at the share, the slack and admissibility are
    # not features of the paper observation
    assert not {"upload", "slack", "admissible", "energy"} & set(PAPER_DEST_FEATURES)


def test_a_run_trains_with_its_learners_own_settings(params):
    """Runner applies training.by_method for its learner only."""
    from lain.marl.train import Runner
    p = with_overrides(params, {**TINY, "training.by_method": {"happo": {"credit": "team"}}})
    assert Runner("happo", p, seed=0).cfg.credit == "team"
    assert Runner("dhappo", p, seed=0).cfg.credit == params.training.credit == "agent"
