"""PettingZoo ``ParallelEnv`` over one episode of :class:`lain.env.BatchedEnv` (n_envs = 1).

    >>> from lain.pz import parallel_env
    >>> env = parallel_env(scenario__n_uavs=2, scenario__k_pull=4, scenario__slots=10)
    >>> obs, infos = env.reset(seed=0)

Agents are ``uav_0 .. uav_{U-1}``; they all live for the whole episode (``scenario.slots``
steps) and all terminate together at its end (finite horizon; the time fraction is in the
observation and the state, so this is a termination, not a truncation).

Observation of an agent: ``{"observation": float32 (obs_dim,), "action_mask": int8
(k_pull * n_dest,)}``, the mask one flat array beside the observation as in PettingZoo's classic
envs: the form SB3's ``MultiInputPolicy`` takes (no nested space) and masked learners read
(sb3-contrib's MaskablePPO splits it by the action's ``nvec``). ``mask.reshape(k_pull, n_dest)``
gives the rows: row j allows destination d for the task in pull slot j; an empty slot allows only
0 (local), which is always allowed. ``action_space(agent).sample(mask=obs["action_mask"])``
draws allowed destinations (the space also takes gymnasium's tuple of rows).

Action of an agent: ``MultiDiscrete([n_dest] * k_pull)``, one destination per pull slot
(0 = local, 1..U-1 the other UAVs in index order skipping itself, then the TBSs, then the ABS).
A missing agent in the ``actions`` dict means all-local. Values outside [0, n_dest) raise
ValueError.

Masked choices: a destination the mask forbids (e.g. from ``action_space(agent).sample()``
without the mask) is replaced by 0 (local, always allowed): the simulator's own rule with
``BatchedEnv(..., masked="local")``, the one place it is implemented, and
``infos[agent]["masked_replaced"]`` counts those replacements in the agent's step (it is always
present; callers that respect the mask always see 0). Replacements in empty slots do not
change anything, but are counted too.

Reward of an agent: the simulator's per-UAV reward of the slot (Eq. 38), as a float. The sum
over the episode, averaged over the agents, is ``env.batched.metrics()["episode_reward"]``.

Final observation: the simulator resets itself when the episode ends and returns the *next*
episode's first observation; the wrapper does not expose it. The final step returns, as the
observations (and ``state()``), the last observation of the ending episode, i.e. the one the
agents acted on in the last slot. The next episode's first observation (already drawn by the
simulator) is returned by the next ``reset()`` without a seed.

``reset(seed=s)`` rebuilds the simulator with seed ``s`` (episode 0 of that seed, so the same
seed gives the same episode); ``reset()`` without a seed goes on to the seed's next episode.
``stream=i`` plays the seed's episode stream i: ``lain.evaluate.evaluate(..., seed=s)``'s episode
i is ``parallel_env(..., stream=i)``'s ``reset(seed=s)``.

Trained elsewhere, played here: a policy trained on this env with parameter sharing (e.g. SB3's
PPO through SuperSuit's vector env, PettingZoo's tutorial path) is an offloader of
``lain.evaluate`` through :class:`ModelOffloader`; :func:`vec_action_masks` gives MaskablePPO
the masks of SuperSuit's vector env. docs/layout.md shows both.

Per task instead of per slot: ``aec_env`` (lain.pz_aec) is the AECEnv with one turn per pulled
task, in the sub-steps lain's own learners decide in.
"""
from __future__ import annotations

import inspect
from pathlib import Path
from typing import Any, Mapping

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from lain.config import Params, params_from
from lain.env import BatchedEnv, Step

__all__ = ["parallel_env", "IAGCNParallelEnv", "FlatMaskMultiDiscrete", "ModelOffloader",
           "vec_action_masks", "aec_env"]


def parallel_env(params: Params | str | Path | None = None, seed: int = 0, stream: int = 0,
                 **overrides: Any) -> "IAGCNParallelEnv":
    """The IAGCN ParallelEnv. ``params``: a Params object, a params.yaml path, or None for
    ``params.yaml`` in the current directory. ``stream``: which of the seed's episode streams
    it plays. ``overrides``: dotted keys with ``__`` for the dots, e.g. ``scenario__n_uavs=2``
    (validated: a bad value raises ConfigError)."""
    return IAGCNParallelEnv(params_from(params, **overrides), seed=seed, stream=stream)


class FlatMaskMultiDiscrete(spaces.MultiDiscrete):
    """MultiDiscrete whose ``sample(mask=...)`` also takes the rows' masks concatenated (the
    observation's flat ``action_mask``): gymnasium's own takes only a tuple of rows, and
    PettingZoo's API test passes the observation's mask as it is."""

    def sample(self, mask=None, probability=None):
        if mask is not None and not isinstance(mask, tuple):
            mask = tuple(np.split(np.asarray(mask, np.int8), np.cumsum(self.nvec)[:-1]))
        return super().sample(mask=mask, probability=probability)


def _agent_obs(obs: np.ndarray, mask: np.ndarray) -> dict[str, np.ndarray]:
    """Agent observation(s) from the simulator's obs (..., obs_dim) and mask (..., k_pull,
    n_dest): the one packing, shared by the env and ModelOffloader."""
    return {"observation": obs,
            "action_mask": mask.reshape(*mask.shape[:-2], -1).astype(np.int8)}


class IAGCNParallelEnv(ParallelEnv):
    """See the module docstring. The simulator is ``self.batched`` (a BatchedEnv, n_envs=1)."""

    metadata = {"name": "lain_iagcn_v0", "render_modes": []}

    def __init__(self, params: Params, seed: int = 0, stream: int = 0):
        self.params = params
        self.scenario = params.scenario
        self.render_mode = None
        self.seed, self.stream = int(seed), int(stream)
        self.batched = self._make(self.seed)
        b = self.batched
        self.n_uavs, self.k_pull, self.n_dest = b.n_agents, b.k_pull, b.n_dest
        self.possible_agents = [f"uav_{u}" for u in range(self.n_uavs)]
        self.agents: list[str] = []
        self._index = {a: u for u, a in enumerate(self.possible_agents)}
        self.state_space = spaces.Box(0.0, np.inf, (b.state_dim,), np.float32)
        self._obs_space = spaces.Dict({
            "observation": spaces.Box(0.0, np.inf, (b.obs_dim,), np.float32),
            "action_mask": spaces.MultiBinary(self.k_pull * self.n_dest),
        })
        self._act_space = {a: FlatMaskMultiDiscrete(np.full(self.k_pull, self.n_dest))
                           for a in self.possible_agents}
        self._step: Step | None = None      # what the agents see now
        self._pending: Step | None = None   # the simulator's next-episode start, not yet shown
        self._started = False

    def _make(self, seed: int) -> BatchedEnv:
        return BatchedEnv(self.scenario, n_envs=1, seed=seed, ledger=False, masked="local",
                          episode_ids=[self.stream])

    # --- spaces --------------------------------------------------------------------------
    # Built once: the same object on every call (pettingzoo's API test checks this).
    def observation_space(self, agent: str) -> spaces.Space:
        if agent not in self._index:
            raise KeyError(f"observation_space: unknown agent {agent!r}")
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Space:
        return self._act_space[agent]

    # --- episode -------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self.seed = int(seed)
            self.batched = self._make(self.seed)
            for i, a in enumerate(self.possible_agents):
                self._act_space[a].seed(self.seed + i)
            self._pending = None
            self._step = self.batched.reset()
        elif self._pending is not None:
            self._step, self._pending = self._pending, None
        else:
            self._step = self.batched.reset()
        self._started = True
        self.agents = list(self.possible_agents)
        return self._observations(self._step), self._infos(self._step, None)

    def step(self, actions: Mapping[str, Any]):
        if not self._started:
            raise RuntimeError("step: call reset() first")
        if not self.agents:
            raise RuntimeError("step: the episode has ended; call reset()")
        cur = self._step
        U, K, D = self.n_uavs, self.k_pull, self.n_dest
        a = np.zeros((U, K), np.int64)
        for agent, act in actions.items():
            u = self._index.get(agent)
            if u is None:
                raise ValueError(f"actions: unknown agent {agent!r}; agents: {self.agents}")
            act = np.asarray(act)
            if act.shape != (K,):
                raise ValueError(f"actions[{agent!r}]: expected shape ({K},), got {act.shape}")
            if not np.issubdtype(act.dtype, np.integer):
                raise ValueError(f"actions[{agent!r}]: expected integers, got {act.dtype}")
            a[u] = act
        if a.min() < 0 or a.max() >= D:
            raise ValueError(f"actions: destinations must be in [0, {D})")
        nxt = self.batched.step(a[None])                   # masked choices -> local (the env's rule)
        n_rep = self.batched.masked_replaced[0]
        done = bool(nxt.done[0])
        rewards = {ag: float(nxt.reward[0, u]) for u, ag in enumerate(self.possible_agents)}
        if done:
            # The simulator already started the next episode: keep its start for reset(), and
            # show the last observation of this episode (the one acted on).
            self._pending = nxt
            shown = cur
        else:
            self._step = shown = nxt
        obs = self._observations(shown)
        infos = self._infos(shown, n_rep)
        terms = dict.fromkeys(self.possible_agents, done)
        truncs = dict.fromkeys(self.possible_agents, False)
        if done:
            self.agents = []
        return obs, rewards, terms, truncs, infos

    def _observations(self, st: Step) -> dict[str, dict[str, Any]]:
        return {ag: _agent_obs(st.obs[0, u], st.action_mask[0, u])
                for u, ag in enumerate(self.possible_agents)}

    def _infos(self, st: Step, n_rep: np.ndarray | None) -> dict[str, dict[str, Any]]:
        return {ag: {"active": st.active[0, u],
                     "masked_replaced": 0 if n_rep is None else int(n_rep[u])}
                for u, ag in enumerate(self.possible_agents)}

    # --- the rest of the API -----------------------------------------------------------------
    def state(self) -> np.ndarray:
        """The global state (float32, state_space): at the episode's end, its last state."""
        if self._step is None:
            raise RuntimeError("state: call reset() first")
        return self._step.state[0].copy()

    def render(self) -> None:
        return None

    def close(self) -> None:
        pass


class ModelOffloader:
    """A policy trained on this env with parameter sharing, as an offloader ``(env, step) ->
    actions`` that ``lain.evaluate.evaluate`` plays beside the paper's methods. ``model``:
    anything with ``predict(obs, deterministic=True) -> (actions, state)`` taking a batch of
    agent observations (an SB3 model; MaskablePPO is handed the masks as ``action_masks``).
    Every UAV of every episode is one row of the batch, packed as this env packs it; a
    destination the mask forbids is played as local, as this env plays it, and counted in
    ``masked_replaced``. ``name``: the ``method`` column (default: the model's class name)."""

    def __init__(self, model, name: str | None = None):
        self.model = model
        self.__name__ = name or type(model).__name__
        self._pass_masks = "action_masks" in inspect.signature(model.predict).parameters
        self.masked_replaced = 0

    def __call__(self, env: BatchedEnv, step: Step) -> np.ndarray:
        E, U, K, D = step.action_mask.shape
        obs = _agent_obs(step.obs.reshape(E * U, -1), step.action_mask.reshape(E * U, K, D))
        kw = {"action_masks": obs["action_mask"].astype(bool)} if self._pass_masks else {}
        act, _ = self.model.predict(obs, deterministic=True, **kw)
        act = np.asarray(act, np.int64).reshape(E, U, K)
        allowed = np.take_along_axis(step.action_mask, act[..., None], axis=-1)[..., 0]
        self.masked_replaced += int((~allowed).sum())
        return np.where(allowed, act, 0)


def vec_action_masks(venv):
    """``venv``, an SB3 VecEnv of this env's agents (SuperSuit's ``concat_vec_envs_v1(...,
    base_class="stable_baselines3")``), with the ``action_masks()`` method that sb3-contrib's
    MaskablePPO asks its env for: the flat masks of the latest observations. SuperSuit's vector
    env has no such method, and MaskablePPO does not read masks from the observation."""
    from stable_baselines3.common.vec_env import VecEnvWrapper   # SB3: a test extra

    class VecActionMasks(VecEnvWrapper):
        def reset(self):
            self._obs = self.venv.reset()
            return self._obs

        def step_wait(self):
            out = self.venv.step_wait()
            self._obs = out[0]     # after a done, the next episode's start: what is acted on
            return out

        def has_attr(self, attr_name):
            return attr_name == "action_masks" or super().has_attr(attr_name)

        def env_method(self, method_name, *args, indices=None, **kwargs):
            if method_name != "action_masks":
                return self.venv.env_method(method_name, *args, indices=indices, **kwargs)
            masks = self._obs["action_mask"].astype(bool)
            return list(masks[self._get_indices(indices)])

    return VecActionMasks(venv)


from lain.pz_aec import aec_env  # noqa: E402  the per-task AEC env (lain.pz_aec imports nothing here)
