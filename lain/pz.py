"""PettingZoo ``ParallelEnv`` over one episode of :class:`lain.env.BatchedEnv` (n_envs = 1).

    >>> from lain.pz import parallel_env
    >>> env = parallel_env(scenario__n_uavs=2, scenario__k_pull=4, scenario__slots=10)
    >>> obs, infos = env.reset(seed=0)

Agents are ``uav_0 .. uav_{U-1}``; they all live for the whole episode (``scenario.slots``
steps) and all terminate together at its end (finite horizon; the time fraction is in the
observation and the state, so this is a termination, not a truncation).

Observation of an agent: ``{"observation": float32 (obs_dim,), "action_mask": tuple of k_pull
int8 arrays (n_dest,)}``. The mask is a *tuple of rows* because that is the form gymnasium's
``MultiDiscrete.sample(mask=...)`` takes (and what ``pettingzoo.test`` passes to it); use
``np.stack(obs["action_mask"])`` for the (k_pull, n_dest) array. Row j allows destination d for
the task in pull slot j; an empty slot allows only 0 (local), which is always allowed.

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
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from lain.config import Params, load_params, with_overrides
from lain.env import BatchedEnv, Step

__all__ = ["parallel_env", "IAGCNParallelEnv"]


def parallel_env(params: Params | str | Path | None = None, seed: int = 0,
                 **overrides: Any) -> "IAGCNParallelEnv":
    """The IAGCN ParallelEnv. ``params``: a Params object, a params.yaml path, or None for
    ``params.yaml`` in the current directory. ``overrides``: dotted keys with ``__`` for the
    dots, e.g. ``scenario__n_uavs=2`` (validated: a bad value raises ConfigError)."""
    if params is None:
        params = load_params()
    elif isinstance(params, (str, Path)):
        params = load_params(params)
    elif not isinstance(params, Params):
        raise TypeError(f"params: expected Params, a path or None, got {type(params).__name__}")
    dotted = {k.replace("__", "."): v for k, v in overrides.items()}
    return IAGCNParallelEnv(with_overrides(params, dotted), seed=seed)


class IAGCNParallelEnv(ParallelEnv):
    """See the module docstring. The simulator is ``self.batched`` (a BatchedEnv, n_envs=1)."""

    metadata = {"name": "lain_iagcn_v0", "render_modes": []}

    def __init__(self, params: Params, seed: int = 0):
        self.params = params
        self.scenario = params.scenario
        self.render_mode = None
        self.seed = int(seed)
        self.batched = self._make(self.seed)
        b = self.batched
        self.n_uavs, self.k_pull, self.n_dest = b.n_agents, b.k_pull, b.n_dest
        self.possible_agents = [f"uav_{u}" for u in range(self.n_uavs)]
        self.agents: list[str] = []
        self._index = {a: u for u, a in enumerate(self.possible_agents)}
        self.state_space = spaces.Box(0.0, np.inf, (b.state_dim,), np.float32)
        self._obs_space = spaces.Dict({
            "observation": spaces.Box(0.0, np.inf, (b.obs_dim,), np.float32),
            "action_mask": spaces.Tuple([spaces.MultiBinary(self.n_dest)] * self.k_pull),
        })
        self._act_space = {a: spaces.MultiDiscrete(np.full(self.k_pull, self.n_dest))
                           for a in self.possible_agents}
        self._step: Step | None = None      # what the agents see now
        self._pending: Step | None = None   # the simulator's next-episode start, not yet shown
        self._started = False

    def _make(self, seed: int) -> BatchedEnv:
        return BatchedEnv(self.scenario, n_envs=1, seed=seed, ledger=False, masked="local")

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
        mask = st.action_mask[0].astype(np.int8)
        return {ag: {"observation": st.obs[0, u], "action_mask": tuple(mask[u])}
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
