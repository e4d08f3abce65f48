"""The simulator: hand-checked slots, invariants over random scenarios, determinism."""
import numpy as np
import pandas as pd
import pytest
from hypothesis import given, strategies as st

from lain.channel import ground_gain, spectral_efficiency, dbm_to_w
from lain.config import with_overrides
from lain.env import OUTCOMES, BatchedEnv, _admit

SMALL = {"scenario.slots": 12, "scenario.epoch_slots": 5, "scenario.k_pull": 6}


def run_episode(env, policy, rng=None):
    step = env.reset()
    seen = []
    for _ in range(env.scenario.slots):
        a = policy(step, rng)
        seen.append((step, a, env.inside().copy(), env.pos.copy()))
        step = env.step(a)
    return seen


def random_masked(step, rng):
    g = rng.random(step.action_mask.shape) * step.action_mask
    return g.argmax(-1)


def one_area_everywhere(params, **extra):
    """One area covering the whole region: every UAV is always inside it."""
    o = {**SMALL, "scenario.areas": [dict(x=500.0, y=500.0, radius=800.0, backlog=extra.pop(
        "backlog", 5), arrival_rate=extra.pop("rate", 0.0))], **extra}
    return with_overrides(params, o).scenario


def test_local_fifo_matches_hand_sum(params):
    sc = one_area_everywhere(params, backlog=5, **{"scenario.n_uavs": 1,
                                                  "scenario.task.deadline_slots_min": 50,
                                                  "scenario.task.deadline_slots_max": 50})
    env = BatchedEnv(sc, n_envs=1, seed=3, assigner="nearest", ledger=True)
    run_episode(env, lambda s, r: np.zeros(s.active.shape, int))
    led = env.ledger().sort_values("task_id")
    assert len(led) == 5 and (led.status == "succeeded").all()
    service = led.size_bits.to_numpy() * 300 / 2e9          # d c / f_u, in FIFO order
    np.testing.assert_allclose(led.t_cp_s.to_numpy(), np.cumsum(service))


def test_offload_to_tbs_shares_bandwidth_and_queues(params):
    sc = one_area_everywhere(params, backlog=3, **{"scenario.n_uavs": 1,
                                                  "scenario.task.deadline_slots_min": 50,
                                                  "scenario.task.deadline_slots_max": 50})
    env = BatchedEnv(sc, n_envs=1, seed=4, assigner="nearest", ledger=True)
    step = env.reset()
    pos = env.pos[0, 0].copy()
    tbs = sc.tbs[0]
    d = np.sqrt((pos[0] - tbs.x) ** 2 + (pos[1] - tbs.y) ** 2 + (30.0 - tbs.height) ** 2)
    se = spectral_efficiency(0.5, ground_gain(d, -50.0), dbm_to_w(-114.0))
    rate = 1e7 / 3 * se                                      # three uploads share the TBS
    a = np.zeros(step.active.shape, int)
    a[step.active] = 1                                       # U = 1: action 1 is TBS 0
    env.step(a)
    for _ in range(sc.slots - 1):
        env.step(np.zeros(step.active.shape, int))
    led = env.ledger().sort_values("task_id")
    bits = led.size_bits.to_numpy()
    # Eq. 19-20: own upload at the shared rate + the compute queued before it + its own compute.
    np.testing.assert_allclose(led.t_cp_s.to_numpy(), bits / rate + np.cumsum(bits * 300 / 3e9),
                               rtol=1e-9)
    assert (led.destination == "tbs0").all()
    m = env.metrics().iloc[0]
    e_proc = (0.5 * bits / rate + 1e-28 * 9e18 * bits * 300).sum()
    assert m.energy_proc_j == pytest.approx(e_proc)


def test_late_task_is_dropped_and_costs_nothing(params):
    # deadline 1 slot; a task sent to a node whose queue is longer than that is late.
    sc = one_area_everywhere(params, backlog=40, **{"scenario.n_uavs": 1, "scenario.k_pull": 40,
                                                   "scenario.task.deadline_slots_min": 1,
                                                   "scenario.task.deadline_slots_max": 1})
    env = BatchedEnv(sc, n_envs=1, seed=0, assigner="nearest", ledger=True)
    run_episode(env, lambda s, r: np.zeros(s.active.shape, int))
    led = env.ledger()
    ok, late = led[led.status == "succeeded"], led[led.status == "late"]
    assert len(ok) > 0 and len(late) > 0
    assert (ok.t_cp_s <= ok.deadline_s).all() and (late.t_cp_s > late.deadline_s).all()
    # Only succeeded tasks used energy: local energy is kappa f^2 d c of those alone.
    m = env.metrics().iloc[0]
    assert m.energy_proc_j == pytest.approx((1e-28 * 4e18 * ok.size_bits * 300).sum())
    # Late tasks did not occupy the CPU: the succeeded ones' t_cp are their own cumulative sums.
    np.testing.assert_allclose(np.sort(ok.t_cp_s.to_numpy()),
                               np.cumsum(ok.sort_values("task_id").size_bits * 300 / 2e9))


def test_admitted_uploads_share_the_band_among_themselves(params):
    """A late task uses no bandwidth (SPEC 3): the admitted uploads share B among themselves,
    and each admitted task meets its deadline at that share."""
    sc = one_area_everywhere(params, backlog=40, **{"scenario.n_uavs": 1, "scenario.k_pull": 40,
                                                   "scenario.task.deadline_slots_min": 1,
                                                   "scenario.task.deadline_slots_max": 1})
    env = BatchedEnv(sc, n_envs=1, seed=5, assigner="nearest", ledger=True)
    step = env.reset()
    pos = env.pos[0, 0].copy()
    a = np.zeros(step.active.shape, int)
    a[step.active] = 1                                                  # all to TBS 0
    step = env.step(a)
    for _ in range(sc.slots - 1):
        step = env.step(np.zeros(step.active.shape, int))
    led = env.ledger()
    first = led[led.dispatch_s == 0.0].sort_values("task_id")
    ok = first[first.status == "succeeded"]
    assert 0 < len(ok) < len(first) == 40                               # some late, some not
    tbs = sc.tbs[0]
    d = np.sqrt((pos[0] - tbs.x) ** 2 + (pos[1] - tbs.y) ** 2 + (30.0 - tbs.height) ** 2)
    se = spectral_efficiency(0.5, ground_gain(d, -50.0), dbm_to_w(-114.0))
    rate = 1e7 / len(ok) * se                                           # shared by the admitted
    bits = ok.size_bits.to_numpy()
    t_cp = bits / rate + np.cumsum(bits * 300 / 3e9)
    np.testing.assert_allclose(ok.t_cp_s.to_numpy(), t_cp, rtol=1e-9)
    assert (t_cp <= ok.deadline_s.to_numpy() + 1e-12).all()


def test_unserved_is_an_area_no_uav_visits(params):
    """One UAV and two areas, the UAV kept on area 0, which covers the region: every task of
    area 1 expires unserved; area 0's expired tasks waited with the UAV there."""
    o = {**SMALL, "scenario.n_uavs": 1, "scenario.k_pull": 1,
         "scenario.areas": [dict(x=500.0, y=500.0, radius=800.0, backlog=10, arrival_rate=2.0),
                            dict(x=900.0, y=900.0, radius=50.0, backlog=10, arrival_rate=2.0)]}
    sc = with_overrides(params, o).scenario
    env = BatchedEnv(sc, n_envs=1, seed=3, assigner=lambda env: np.zeros((1, 1), np.int64),
                     ledger=True)
    run_episode(env, lambda step, rng: np.zeros(step.active.shape, int))
    led, met = env.ledger(), env.metrics().iloc[0]
    far, near = led[led.area == 1], led[led.area == 0]
    assert (far.status.isin(["expired", "pending"])).all()
    assert far.unserved.equals(far.status == "expired") and far.unserved.any()
    assert not near.unserved.any() and (near.status == "expired").any()
    assert met.n_unserved == far.unserved.sum()
    assert met.share_expired_unserved == pytest.approx(far.unserved.sum() / len(led))
    assert met.share_expired_waiting == pytest.approx((near.status == "expired").sum() / len(led))


def test_n_uploads_to_the_abs_in_one_slot_by_hand(params):
    """n same-slot uploads to one node: task j completes at t0 + n u + j s (Eq. 19-20, u the
    full-band upload, s = d c / f), and the node's queue after the slot holds n s - tau."""
    n = 20
    sc = one_area_everywhere(params, backlog=n, **{"scenario.n_uavs": 1, "scenario.k_pull": n,
                                                  "scenario.task.size_rel_halfwidth": 0.0,
                                                  "scenario.task.deadline_slots_min": 50,
                                                  "scenario.task.deadline_slots_max": 50})
    env = BatchedEnv(sc, n_envs=1, seed=1, assigner="nearest", ledger=True)
    step = env.reset()
    abs_node = env.n_nodes - 1
    u = 0.75e6 / (1e7 * env.slot_view().se[0, 0, abs_node])           # full-band upload, s
    s = 0.75e6 * 300 / 4e9                                              # 56.25 ms on the ABS
    a = np.where(step.active, env.n_dest - 1, 0)                       # all to the ABS
    env.step(a)
    assert env.work[0, abs_node] == pytest.approx(n * s - 1.0)          # compute only, less tau
    for _ in range(sc.slots - 1):
        env.step(np.zeros(step.active.shape, int))
    led = env.ledger().sort_values("task_id")
    assert (led.status == "succeeded").all() and (led.destination == "abs").all()
    np.testing.assert_allclose(led.t_cp_s.to_numpy(), n * u + s * np.arange(1, n + 1),
                               rtol=1e-9)


def test_a_saturated_node_computes_nearly_all_the_time(params):
    """Every UAV inside its area from t = 0, every task to the ABS at 3.2x its compute
    capacity: the ABS's compute queue is non-empty at the end of nearly every slot (under the
    old "busy until t_cp" rule, which charged uploads to the CPU, it computed 53% of the time)."""
    sc = with_overrides(params, {"scenario.areas": [
        dict(x=500.0, y=500.0, radius=800.0, backlog=80, arrival_rate=56.0)]}).scenario
    env = BatchedEnv(sc, n_envs=2, seed=0, assigner="nearest")
    step = env.reset()
    busy = []
    for _ in range(sc.slots - 1):
        step = env.step(np.where(step.active, env.n_dest - 1, 0))
        busy.append(env.work[:, -1] > 0)                  # busy for the whole slot just ended
    assert np.mean(busy) >= 0.85


@given(seed=st.integers(0, 10_000), n=st.integers(1, 40), n_nodes=st.integers(1, 4),
       t0=st.sampled_from([0.0, 3.0]))
def test_admission_agrees_with_the_shares(params, seed, n, n_nodes, t0):
    """On random slots: every admitted task meets its deadline at the final shares (B over the
    uploads admitted at its node), W grows by the admitted tasks' compute only, a node takes its
    tasks in (task slot, UAV) order, and no rejected task could join the tasks admitted before
    it, at the share it would then get, without it or one of them missing its deadline."""
    rng = np.random.default_rng(seed)
    E, U, K, N = 2, 4, 12, 2 * n_nodes
    act_idx = np.sort(rng.choice(E * U * K, size=n, replace=False))     # pulled (e, u, j)
    e, u, j = np.unravel_index(act_idx, (E, U, K))
    key = e * N + rng.integers(0, n_nodes, n) * 2                        # some queues unused
    w0 = rng.uniform(0, 1.5, E * N) * (rng.random(E * N) < 0.7)
    up = np.where(rng.random(n) < 0.8, rng.uniform(0.001, 0.2, n), 0.0)   # 0: local task
    serve = rng.uniform(0.01, 0.3, n)
    dl = t0 + rng.uniform(0.05, 3.0, n)
    w_after = w0.copy()
    t_cp, ok, n_up = _admit(act_idx, E, U, K, key, up, serve, dl, t0, w_after)
    untouched = np.setdiff1d(np.arange(w0.size), key)
    np.testing.assert_array_equal(w_after[untouched], w0[untouched])   # no task: W unchanged
    for q in np.unique(key):
        idx = np.flatnonzero(key == q)
        idx = idx[np.lexsort((u[idx], j[idx]))]          # this queue's FIFO: (task slot, UAV)
        adm = idx[ok[idx]]
        n_final = (up[adm] > 0).sum()
        assert n_up[q] == n_final
        np.testing.assert_allclose(w_after[q], w0[q] + serve[adm].sum())    # Eq. 20: compute only
        w = w0[q] + np.cumsum(serve[adm]) - serve[adm]   # compute queued before each
        np.testing.assert_allclose(t_cp[adm], t0 + n_final * up[adm] + w + serve[adm])
        assert (t_cp[adm] <= dl[adm] + 1e-12).all()
        pos = {int(i): k for k, i in enumerate(idx)}     # place in the queue
        for i in idx[~ok[idx]]:
            group = np.array([a for a in adm if pos[int(a)] < pos[int(i)]] + [i])
            n_i = n_final + (up[i] > 0)
            w_g = w0[q] + np.cumsum(serve[group]) - serve[group]
            assert (t0 + n_i * up[group] + w_g + serve[group] > dl[group] + 1e-12).any()


@given(seed=st.integers(0, 10_000), n_uavs=st.integers(1, 12),
       bandwidth=st.floats(1e6, 2e7), k_pull=st.integers(1, 8),
       assigner=st.sampled_from(["nearest", "vcg", "paper-greedy"]))
def test_invariants_random(params, seed, n_uavs, bandwidth, k_pull, assigner):
    sc = with_overrides(params, {**SMALL, "scenario.n_uavs": n_uavs, "scenario.k_pull": k_pull,
                                 "scenario.channel.bandwidth_hz": bandwidth,
                                 "scenario.areas": [dict(a) for a in
                                                    params.model_dump()["scenario"]["areas"]]}
                        ).scenario
    env = BatchedEnv(sc, n_envs=2, seed=seed, assigner=assigner, ledger=True)
    rng = np.random.default_rng(seed)
    seen = run_episode(env, random_masked, rng)
    for step, a, inside, pos in seen:
        # a UAV outside its area dispatches nothing
        assert not step.active[~inside].any()
        # masks: empty slots allow only local; chosen actions are allowed
        assert step.action_mask[..., 0].all()
        assert not step.action_mask[~step.active][:, 1:].any()
        assert np.take_along_axis(step.action_mask, a[..., None], -1).all()
        # UAVs stay in the region
        assert (pos >= 0).all() and (pos <= sc.region_m).all()
    led, met = env.ledger(), env.metrics()
    # every task ends in exactly one state
    assert set(led.status) <= {"succeeded", "late", "rejected", "expired", "pending"}
    assert len(led) == met.n_tasks.sum()
    assert not led.duplicated(["env", "episode", "task_id"]).any()
    # a succeeded task meets its deadline; a late one misses it; a rejected one would meet it
    # but is an upload whose share would have made an upload admitted before it at that node
    # miss its own (lain/env.py _admit)
    disp = led[led.status.isin(["succeeded", "late", "rejected"])]
    meets = disp.t_cp_s <= disp.deadline_s
    assert meets[disp.status == "succeeded"].all()
    assert not meets[disp.status == "late"].any()
    rejected = disp[disp.status == "rejected"]
    assert meets[rejected.index].all() and (rejected.destination != rejected.dispatcher).all()
    assert led[~led.status.isin(["succeeded", "late", "rejected"])].t_cp_s.isna().all()
    # unserved: exactly the expired tasks whose area had no UAV inside at any slot from their
    # arrival slot to the last slot before their deadline (recomputed from inside_counts)
    ins = env.inside_counts().set_index(["env", "episode", "area", "slot"]).n_inside
    for r in led.itertuples():
        window = range(int(r.arrival_s / sc.slot_s),
                       min(int(np.ceil(r.deadline_s / sc.slot_s - 1e-9)), sc.slots))
        nobody = all(ins[(r.env, r.episode, r.area, s)] == 0 for s in window)
        assert r.unserved == (nobody and r.status == "expired")
    # metrics recompute from the ledger
    for (e,), g in led.groupby(["env"]):
        row = met[met.env == e].iloc[0]
        ok = g[g.status == "succeeded"]
        assert row.n_succeeded == len(ok)
        for k in ("late", "rejected", "expired", "pending"):
            assert row[f"n_{k}"] == (g.status == k).sum()
        assert row.n_unserved == g.unserved.sum()
        assert row.share_expired_waiting == pytest.approx(
            ((g.status == "expired") & ~g.unserved).mean())
        assert sum(row[f"share_{k}"] for k in OUTCOMES) == pytest.approx(1.0)
        assert row.completion_ratio == pytest.approx(len(ok) / len(g))
        assert row.bits_succeeded == pytest.approx(ok.size_bits.sum())
        if len(ok):
            assert row.avg_latency_s == pytest.approx((ok.t_cp_s - ok.arrival_s).mean())
        assert row.energy_efficiency_bit_per_j == pytest.approx(ok.size_bits.sum() / row.energy_j)
    # energies are non-negative
    assert (met.energy_fly_j >= 0).all() and (met.energy_proc_j >= 0).all()
    # masked destinations are never used: another UAV as destination only within range
    assert (led.destination.isin(env.node_names()) | (led.destination == "none")).all()


def test_masked_action_is_refused(params):
    sc = one_area_everywhere(params, backlog=5, **{"scenario.n_uavs": 3,
                                                  "scenario.uav_range_m": 0.0})
    env = BatchedEnv(sc, n_envs=1, seed=0, assigner="nearest")
    step = env.reset()
    assert step.active.any()
    a = np.zeros(step.active.shape, int)
    a[step.active] = 1                                        # another UAV: out of range 0 m
    with pytest.raises(ValueError, match="masked"):
        env.step(a)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros((1, 3, 2), int))


def test_deterministic(params):
    sc = with_overrides(params, SMALL).scenario
    out = []
    for _ in range(2):
        env = BatchedEnv(sc, n_envs=3, seed=11, ledger=True)
        run_episode(env, random_masked, np.random.default_rng(5))
        out.append((env.ledger(), env.metrics()))
    pd.testing.assert_frame_equal(out[0][0], out[1][0])
    pd.testing.assert_frame_equal(out[0][1], out[1][1])


def test_episode_does_not_depend_on_batch_size(params):
    sc = with_overrides(params, SMALL).scenario
    local = lambda s, r: np.zeros(s.active.shape, int)
    a = BatchedEnv(sc, n_envs=1, seed=7, ledger=True)
    b = BatchedEnv(sc, n_envs=4, seed=7, ledger=True)
    run_episode(a, local), run_episode(b, local)
    la, lb = a.ledger(), b.ledger()
    pd.testing.assert_frame_equal(la, lb[lb.env == 0].reset_index(drop=True))


def test_episode_ids_replay_the_same_episodes_side_by_side(params):
    sc = with_overrides(params, SMALL).scenario
    local = lambda s, r: np.zeros(s.active.shape, int)
    a = BatchedEnv(sc, n_envs=2, seed=7)
    b = BatchedEnv(sc, n_envs=4, seed=7, episode_ids=[0, 1, 0, 1])
    run_episode(a, local), run_episode(b, local)
    ma, mb = a.metrics().drop(columns="env"), b.metrics().drop(columns="env")
    pd.testing.assert_frame_equal(ma, mb.iloc[:2].reset_index(drop=True))
    pd.testing.assert_frame_equal(ma, mb.iloc[2:].reset_index(drop=True))
    with pytest.raises(ValueError, match="episode_ids"):
        BatchedEnv(sc, n_envs=2, seed=7, episode_ids=[0])


def test_metrics_accumulate_without_ledger(params):
    sc = with_overrides(params, SMALL).scenario
    on, off = BatchedEnv(sc, 2, seed=1, ledger=True), BatchedEnv(sc, 2, seed=1, ledger=False)
    run_episode(on, random_masked, np.random.default_rng(0))
    run_episode(off, random_masked, np.random.default_rng(0))
    pd.testing.assert_frame_equal(on.metrics(), off.metrics())
    with pytest.raises(RuntimeError):
        off.ledger()


def test_autoreset_and_step_contract(params):
    sc = with_overrides(params, SMALL).scenario
    env = BatchedEnv(sc, n_envs=2, seed=0)
    step = env.reset()
    assert step.obs.shape == (2, sc.n_uavs, env.obs_dim) and step.obs.dtype == np.float32
    assert step.state.shape == (2, env.state_dim)
    assert step.action_mask.shape == (2, sc.n_uavs, sc.k_pull, sc.n_dest)
    assert np.isfinite(step.obs).all() and np.isfinite(step.state).all()
    for t in range(sc.slots):
        step = env.step(np.zeros(step.active.shape, int))
        assert step.done.all() == (t == sc.slots - 1)
    assert len(env.metrics()) == 2 and env.episode == 1
    assert step.obs[:, :, 3].max() == 0.0                     # time fraction of the new episode


def test_obs_layout_names_every_feature(params):
    env = BatchedEnv(with_overrides(params, SMALL).scenario, n_envs=2, seed=1)
    step = env.step(np.zeros((2, env.n_agents, env.k_pull), np.int64)) if env.reset() else None
    L, G = env.obs_layout, env.state_layout
    parts = list(L.values())
    assert parts[0].start == 0 and parts[-1].stop == env.obs_dim
    assert all(a.stop == b.start for a, b in zip(parts, parts[1:]))       # contiguous, in order
    assert G["time"].stop == env.state_dim
    np.testing.assert_allclose(step.obs[..., L["position"]], env.pos / 1000.0, rtol=1e-6)
    np.testing.assert_allclose(step.obs[..., L["time"]], 1 / env.scenario.slots, rtol=1e-6)
    np.testing.assert_array_equal(step.obs[..., L["task_present"]], step.active)
    np.testing.assert_array_equal(step.obs[..., L["area"]].argmax(-1), env.target)
    np.testing.assert_array_equal(step.state[:, G["observations"]].reshape(step.obs.shape),
                                  step.obs)


def test_rate_and_size_are_on_fixed_scales(params):
    # one policy may play several bandwidths and task sizes: its observation must tell them apart
    sc = with_overrides(params, SMALL).scenario
    wide = with_overrides(params, {**SMALL, "scenario.channel.bandwidth_hz": 2.0e7,
                                   "scenario.task.size_mean_mbit": 1.1}).scenario
    views, obs = [], []
    for s in (sc, wide):                   # nearest areas: the same flight in both scenarios
        env = BatchedEnv(s, n_envs=2, seed=1, assigner="nearest")
        step = env.reset()
        while not step.active.any():
            step = env.step(np.zeros(step.active.shape, np.int64))
        views.append(env.slot_view())
        obs.append(step.obs)
    L = env.obs_layout
    for o, v, hz in zip(obs, views, (1.0e7, 2.0e7)):
        se = np.take_along_axis(v.se, np.broadcast_to(v.dest_node, v.avail.shape), axis=2)
        # by hand: B log2(1 + SNR) over 200 Mbit/s; 0 for local (no link)
        np.testing.assert_allclose(o[..., L["dest_rate"]][..., 1:], se[..., 1:] * hz / 2.0e8,
                                   rtol=1e-5)
        assert (o[..., L["dest_rate"]][..., 0] == 0).all()
        np.testing.assert_allclose(o[..., L["task_size"]], v.bits / 1.0e6, rtol=1e-6)
    # the same positions give the same spectral efficiency: twice the band reads twice the rate
    np.testing.assert_allclose(obs[1][..., L["dest_rate"]], 2 * obs[0][..., L["dest_rate"]],
                               rtol=1e-5)
    assert obs[1][..., L["task_size"]].max() > 1.0 > obs[0][..., L["task_size"]].max()


def test_bursty_arrivals_keep_the_mean_and_plain_poisson_is_unchanged(params):
    """burst_ratio 1 draws exactly what plain Poisson draws (no extra random number); a bursty
    area alternates between lambda r and lambda (2 - r), switching burst_switch of the slots,
    and its mean stays lambda."""
    from lain.world import _arrival_rates, draw_tasks, episode_rng
    sc = params.scenario
    lam = np.array([a.arrival_rate for a in sc.areas])
    plain = _arrival_rates(sc, lam, episode_rng(0, 0, 0))
    assert (plain == lam[:, None]).all()
    rng = episode_rng(0, 0, 0)
    rng.uniform(0.0, sc.region_m, size=(sc.n_uavs, 2))
    counts = rng.poisson(lam[:, None], size=(sc.n_areas, sc.slots))
    d = draw_tasks(sc, 0, np.arange(1), 0)
    np.testing.assert_array_equal(d.n_tasks[0], counts.sum(axis=1) + 20)   # + the backlog
    bursty = with_overrides(params, {"scenario.slots": 20000, "scenario.task.burst_ratio": 1.5,
                                     "scenario.task.burst_switch": 0.1}).scenario
    rates = _arrival_rates(bursty, lam, np.random.default_rng(1))
    assert set(np.unique(rates / lam[:, None])) == {0.5, 1.5}
    assert rates.mean() == pytest.approx(lam.mean(), rel=0.05)
    switched = (np.diff(rates, axis=1) != 0).mean()
    assert switched == pytest.approx(0.1, abs=0.01)


def test_an_assigner_reads_the_epoch_view_at_every_epoch(params):
    """The large timescale sees a read-only view (lain.assigners.EpochView), at the episode's
    start and every epoch_slots slots, never the env itself; its targets are what the UAVs fly
    to."""
    from lain.assigners import EpochView
    sc = with_overrides(params, {**SMALL, "scenario.n_uavs": 2}).scenario
    seen = []

    def to_last_area(view):
        assert isinstance(view, EpochView) and not isinstance(view, BatchedEnv)
        assert view.pos.shape == (view.n_envs, view.n_agents, 2)
        assert view.queued_tasks()[0].shape[:2] == (view.n_envs, view.n_areas)
        seen.append(view.t)
        return np.full((view.n_envs, view.n_agents), view.n_areas - 1, np.int64)
    env = BatchedEnv(sc, n_envs=2, seed=1, assigner=to_last_area)
    run_episode(env, lambda step, rng: np.zeros(step.active.shape, int))
    assert seen[:-1] == list(range(0, sc.slots, sc.epoch_slots))   # the last: the next episode's
    assert (env.target == len(sc.areas) - 1).all()
