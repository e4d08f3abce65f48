"""PettingZoo ``AECEnv`` of the paper's per-task decisions over one episode of
:class:`lain.env.BatchedEnv` (n_envs = 1): one turn per pulled task, as lain's learners decide.

    >>> from lain.pz_aec import aec_env          # also lain.pz.aec_env
    >>> env = aec_env(scenario__n_uavs=2, scenario__k_pull=4, scenario__slots=10)
    >>> env.reset(seed=0)
    >>> for agent in env.agent_iter():
    ...     obs, reward, terminated, truncated, info = env.last()
    ...     env.step(None if terminated else int(obs["action_mask"].nonzero()[0][-1]))

Turns: the order of lain's sub-steps (lain.decisions). Per slot, for sub-step j = 0, 1, ...,
the agents ``uav_u`` with a j-th pulled task, in UAV order; an agent without a task at sub-step
j has no turn there. Sub-step j is observed once (``SlotDecisions.observe_paper(j)``, or
``observe(j)`` under ``observation="derived"``): every agent of the sub-step sees the slot's
admissions of sub-steps 0..j-1 and none of its own sub-step's, exactly what lain's HAPPO /
D-HAPPO actors see; after the sub-step's last agent has chosen, ``SlotDecisions.admit(j,
choices)`` applies its choices. After the slot's last sub-step the simulator steps with the
slot's destinations. A slot in which no agent has a task is stepped (all-local) without any
turn, except that an episode in which no UAV pulls any task (it happens in tiny scenarios)
gets one placeholder turn, uav_0's at the last slot, without a task (only local allowed; it
changes nothing): PettingZoo's API wants live agents after ``reset()``. ``agent_iter()``
therefore yields one turn per pulled task of the episode, then, once the episode has ended,
one last turn per agent (``terminated`` True; the action must be None, as in every PettingZoo
AEC env), after which ``env.agents`` is empty and the iteration stops.

Observation of an agent: ``{"observation": float32 (obs_dim,), "action_mask": int8
(n_dest,)}``: the decision's observation (``training.observation`` of the params, default
"paper": Eq. 36's raw quantities, ``lain.decisions.paper_layout``) and which destinations the
task may go to (0 = local, always allowed; 1..U-1 the other UAVs in index order skipping itself,
then the TBSs, then the ABS). ``observe(agent)`` of an agent without a turn at the current
sub-step gives its row of that sub-step (no task: only local allowed). Action:
``Discrete(n_dest)``, an int (or a NumPy integer of size 1); outside [0, n_dest) raises
ValueError. A destination the mask forbids is played as local (0), as the ParallelEnv plays it,
and ``infos[agent]["masked_replaced"]`` is 1 for that decision (0 otherwise: it describes the
agent's latest decision); ``env.masked_replaced`` counts them over the episode.

Rewards (``training.credit: agent``): each decided task's reward, Eq. 38 of that task
(``Step.task_reward``), credited to the agent whose task it was. They are known once the slot
is admitted, so they are handed out in the step of the slot's last decision: ``rewards`` then
holds every agent's rewards of the slot (the sum over its tasks; 0 in every other step), and
PettingZoo's ``_cumulative_rewards`` carries them to each agent's next ``last()`` (its next
turn, or its final turn at the episode's end). ``infos[agent]["task_rewards"]`` lists the
agent's per-task rewards of the slot just admitted, in the order it decided them (an empty
list in the other steps): the per-decision credit lain's learners use. Over an episode the
rewards sum, per agent, to the ParallelEnv's, and their mean over the agents is
``env.batched.metrics()["episode_reward"]``. All agents terminate together at the episode's
end (finite horizon; time is in the observation), never truncate.

``reset(seed=s)`` rebuilds the simulator with seed ``s`` (episode 0 of the seed); ``reset()``
without a seed goes on to the seed's next episode. ``stream=i`` plays the seed's episode stream
i: ``lain.evaluate.evaluate(..., seed=s)``'s episode i is ``aec_env(..., stream=i)``'s
``reset(seed=s)``.

An outside learner with parameter sharing, PettingZoo's SB3 action-masking tutorial path:
:class:`SingleAgentAEC` (``aec_to_gym``) is the AEC env as one gymnasium env, every agent's
turns one stream of decisions, with ``action_masks()`` for sb3-contrib's MaskablePPO, and
:class:`AECModelOffloader` plays the trained model through ``lain.evaluate``, deciding per task
through the same sub-steps (``lain.decisions.decide_slot``). docs/layout.md shows the path.
"""
from __future__ import annotations

import inspect
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from pettingzoo import AECEnv

from lain.config import Params, params_from
from lain.decisions import SlotDecisions, decide_slot, decision_dims, layout_of
from lain.env import BatchedEnv

__all__ = ["aec_env", "IAGCNAECEnv", "SingleAgentAEC", "aec_to_gym", "AECModelOffloader"]


def aec_env(params: Params | str | Path | None = None, seed: int = 0, stream: int = 0,
            observation: str | None = None, **overrides: Any) -> "IAGCNAECEnv":
    """The per-task AEC env. ``params``: a Params object, a params.yaml path, or None for
    ``params.yaml`` in the current directory. ``stream``: which of the seed's episode streams it
    plays. ``observation``: 'paper' or 'derived' (default: the params' training.observation).
    ``overrides``: dotted keys with ``__`` for the dots, e.g. ``scenario__n_uavs=2`` (validated:
    a bad value raises ConfigError)."""
    params = params_from(params, **overrides)
    return IAGCNAECEnv(params, seed=seed, stream=stream,
                       observation=observation or params.training.observation)


class IAGCNAECEnv(AECEnv):
    """See the module docstring. The simulator is ``self.batched`` (a BatchedEnv, n_envs=1);
    the slot's admission state, ``self.decisions`` (lain.decisions.SlotDecisions)."""

    metadata = {"name": "lain_iagcn_aec_v0", "render_modes": [], "is_parallelizable": False}

    def __init__(self, params: Params, seed: int = 0, stream: int = 0,
                 observation: str = "paper"):
        super().__init__()
        self.params, self.scenario = params, params.scenario
        self.render_mode = None
        self.seed, self.stream = int(seed), int(stream)
        self.batched = self._make(self.seed)
        b = self.batched
        layout_of(observation, b.n_dest, b.n_agents)          # an unknown name stops here
        self.observation = observation
        self.n_uavs, self.k_pull, self.n_dest = b.n_agents, b.k_pull, b.n_dest
        self.obs_dim = decision_dims(b, observation)[0]
        self.possible_agents = [f"uav_{u}" for u in range(self.n_uavs)]
        self.agents: list[str] = []
        self._index = {a: u for u, a in enumerate(self.possible_agents)}
        low = 0.0 if observation == "paper" else -np.inf    # derived: the slack can be < 0
        self._obs_space = spaces.Dict({
            "observation": spaces.Box(low, np.inf, (self.obs_dim,), np.float32),
            "action_mask": spaces.MultiBinary(self.n_dest),
        })
        self._act_space = {a: spaces.Discrete(self.n_dest) for a in self.possible_agents}
        self.decisions: SlotDecisions | None = None
        self._started = False
        self._next_ready = False     # the simulator already started the next episode
        self.masked_replaced = 0

    def _make(self, seed: int) -> BatchedEnv:
        return BatchedEnv(self.scenario, n_envs=1, seed=seed, ledger=False, masked="raise",
                          episode_ids=[self.stream])

    # --- spaces (built once: the same object on every call) ------------------------------
    def observation_space(self, agent: str) -> spaces.Space:
        if agent not in self._index:
            raise KeyError(f"observation_space: unknown agent {agent!r}")
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Space:
        return self._act_space[agent]

    # --- episode -------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None) -> None:
        if seed is not None:
            self.seed = int(seed)
            self.batched = self._make(self.seed)
            for i, a in enumerate(self.possible_agents):
                self._act_space[a].seed(self.seed + i)
            self.batched.reset()
        elif not self._next_ready:
            self.batched.reset()          # the seed's next episode (the first, when new)
        self._next_ready = False
        self._started = True
        self._turned = False         # no turn yet in this episode
        self.agents = list(self.possible_agents)
        self.rewards = dict.fromkeys(self.agents, 0.0)
        self._cumulative_rewards = dict.fromkeys(self.agents, 0.0)
        self.terminations = dict.fromkeys(self.agents, False)
        self.truncations = dict.fromkeys(self.agents, False)
        self.infos = {a: self._info(0, []) for a in self.agents}
        self.masked_replaced = 0
        self._obs = np.zeros((self.n_uavs, self.obs_dim), np.float32)
        self._mask = np.zeros((self.n_uavs, self.n_dest), np.int8)
        self._mask[:, 0] = 1
        self._begin_slot()

    @staticmethod
    def _info(replaced: int, task_rewards: list) -> dict:
        return {"masked_replaced": replaced, "task_rewards": task_rewards}

    def _begin_slot(self) -> None:
        """Open the current slot's sub-steps; a slot without tasks is stepped all-local at
        once, and so on until a slot has a turn or the episode ends."""
        while True:
            d = self.decisions = SlotDecisions(self.batched)
            last = self.batched.t == self.scenario.slots - 1
            if d.view.active[0].any() or (last and not self._turned):
                self._slot = np.zeros((self.n_uavs, self.k_pull), np.int64)
                self._open_substep(0)
                return
            if self._step_simulator():
                return

    def _open_substep(self, j: int) -> None:
        d = self.decisions
        observe = d.observe_paper if self.observation == "paper" else d.observe
        obs, allowed, active = observe(j)
        self._j = j
        self._obs, self._mask = obs[0], allowed[0].astype(np.int8)
        # An episode without any task gets one placeholder turn (uav_0's, without a task):
        # PettingZoo's API wants live agents after reset().
        self._turns = [int(u) for u in np.flatnonzero(active[0])] or [0]
        self._turned = True
        self._choices = np.zeros((1, self.n_uavs), np.int64)
        self.agent_selection = self.possible_agents[self._turns[0]]

    def _step_simulator(self) -> bool:
        """env.step with the slot's destinations; hand out the slot's per-task rewards.
        Returns whether the episode ended (then every agent is terminated)."""
        d = self.decisions
        slot = self._slot if d.view.active[0].any() else np.zeros((self.n_uavs, self.k_pull),
                                                                   np.int64)
        active = d.view.active[0].copy()
        nxt = self.batched.step(slot[None])
        tr = nxt.task_reward[0]
        for u, a in enumerate(self.possible_agents):
            own = tr[u][active[u]]                # in sub-step order: the agent's decisions
            r = float(own.sum())
            self.rewards[a] += r                  # += : a step may also run empty slots
            self._cumulative_rewards[a] += r
            self.infos[a]["task_rewards"] = self.infos[a]["task_rewards"] + own.tolist()
        if bool(nxt.done[0]):
            self._next_ready = True
            self.terminations = dict.fromkeys(self.agents, True)
            self.agent_selection = self.agents[0]
            return True
        return False

    def step(self, action) -> None:
        if not self._started:
            raise RuntimeError("step: call reset() first")
        if not self.agents:
            raise RuntimeError("step: the episode has ended; call reset()")
        agent = self.agent_selection
        if self.terminations[agent] or self.truncations[agent]:
            self._was_dead_step(action)
            return
        a = np.asarray(action)
        if a.size != 1 or not np.issubdtype(a.dtype, np.integer):
            raise ValueError(f"step: {agent}'s action must be one integer destination, got "
                             f"{action!r}")
        a = int(a.reshape(()))
        if not 0 <= a < self.n_dest:
            raise ValueError(f"step: destinations must be in [0, {self.n_dest}), got {a}")
        u = self._index[agent]
        self._cumulative_rewards[agent] = 0.0
        self._clear_rewards()
        for ag in self.agents:
            self.infos[ag]["task_rewards"] = []
        replaced = int(not self._mask[u, a])
        if replaced:
            a = 0                                  # a forbidden destination is played local
        self.masked_replaced += replaced
        self.infos[agent]["masked_replaced"] = replaced
        self._choices[0, u] = a
        self._slot[u, self._j] = a
        self._turns.pop(0)
        if self._turns:
            self.agent_selection = self.possible_agents[self._turns[0]]
            return
        d = self.decisions
        d.admit(self._j, self._choices)          # the sub-step's choices, in UAV order
        if self._j + 1 < d.n_substeps:
            self._open_substep(self._j + 1)
            return
        if not self._step_simulator():
            self._begin_slot()

    def observe(self, agent: str) -> dict[str, np.ndarray]:
        u = self._index[agent]
        return {"observation": self._obs[u].copy(), "action_mask": self._mask[u].copy()}

    def render(self) -> None:
        return None

    def close(self) -> None:
        pass


class SingleAgentAEC(gymnasium.Env):
    """The AEC env as one gymnasium env (PettingZoo's SB3 action-masking tutorial): every
    agent's turns in turn order are one stream of decisions, for one policy shared by the
    agents (parameter sharing). ``reset`` and ``step`` return the observation of the agent whose
    turn is next (its ``"observation"`` array; the agent's one-hot id is in it), and
    ``action_masks()`` its mask, which sb3-contrib's MaskablePPO reads. The reward of a step is
    what the AEC env handed out in it, summed over the agents: the slot's task rewards at the
    slot's last decision, 0 at its other decisions (they are known only once the slot is
    admitted). ``terminated`` at the episode's last decision (the agents' final turns are
    played inside); the next ``reset()`` goes on to the AEC env's next episode, ``reset(seed=s)``
    restarts it at seed s. ``info``: the acting agent's info (``masked_replaced``) and
    ``"agent"``."""

    metadata = {"render_modes": []}

    def __init__(self, env: IAGCNAECEnv):
        self.env = env
        a0 = env.possible_agents[0]
        self.observation_space = env.observation_space(a0)["observation"]
        self.action_space = env.action_space(a0)
        self._done = True

    def reset(self, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.env.reset(seed=seed, options=options)
        self._done = False
        while self.env.agents and self.env.terminations[self.env.agent_selection]:
            self._drain()                       # an episode without a task: the next one
            self.env.reset()
        return self._observe(), {"agent": self.env.agent_selection}

    def _observe(self) -> np.ndarray:
        return self.env.observe(self.env.agent_selection)["observation"]

    def _drain(self) -> None:
        while self.env.agents:
            self.env.step(None)

    def step(self, action):
        if self._done:
            raise RuntimeError("step: the episode has ended; call reset()")
        env = self.env
        agent = env.agent_selection
        env.step(action)
        reward = float(sum(env.rewards.values()))
        info = {**env.infos[agent], "agent": agent}
        terminated = all(env.terminations.values())
        if terminated:
            obs = env.observe(agent)["observation"]     # the last observation acted on
            self._drain()
            self._done = True
        else:
            obs = self._observe()
        return obs, reward, terminated, False, info

    def action_masks(self) -> np.ndarray:
        return self.env.observe(self.env.agent_selection)["action_mask"].astype(bool)

    def render(self) -> None:
        return None


def aec_to_gym(env: IAGCNAECEnv) -> SingleAgentAEC:
    """``SingleAgentAEC(env)``."""
    return SingleAgentAEC(env)


class AECModelOffloader:
    """A model trained on :class:`SingleAgentAEC` as an offloader ``(env, step) -> actions``
    for ``lain.evaluate.evaluate``: every slot's tasks are decided in the AEC env's sub-steps
    (``lain.decisions.decide_slot``) on the same observation, each active (episode, UAV) row of
    sub-step j one ``predict`` row (MaskablePPO is handed the masks as ``action_masks``).
    ``model``: anything with ``predict(obs, deterministic=...) -> (actions, state)``.
    ``observation``: what the model was trained on ('paper', the AEC env's default, or
    'derived'). A destination the mask forbids is played as local and counted in
    ``masked_replaced``. ``name``: the ``method`` column (default: the model's class name)."""

    def __init__(self, model, name: str | None = None, observation: str = "paper",
                 deterministic: bool = True):
        self.model, self.observation, self.deterministic = model, observation, deterministic
        self.__name__ = name or type(model).__name__
        self._pass_masks = "action_masks" in inspect.signature(model.predict).parameters
        self.masked_replaced = 0

    def _check(self, env: BatchedEnv) -> None:
        space = getattr(self.model, "observation_space", None)
        want = decision_dims(env, self.observation)[0]
        if space is not None and tuple(space.shape) != (want,):
            raise ValueError(f"AECModelOffloader: the model takes observations of shape "
                             f"{tuple(space.shape)}, this scenario's {self.observation!r} "
                             f"decisions have ({want},)")

    def __call__(self, env: BatchedEnv, step) -> np.ndarray:
        self._check(env)

        def choose(j, obs, allowed, active, decisions):
            out = np.zeros(active.shape, np.int64)
            if not active.any():
                return out
            rows = obs[active]
            masks = allowed[active]
            kw = {"action_masks": masks} if self._pass_masks else {}
            act, _ = self.model.predict(rows, deterministic=self.deterministic, **kw)
            act = np.asarray(act, np.int64).reshape(-1)
            ok = masks[np.arange(act.size), act]
            self.masked_replaced += int((~ok).sum())
            out[active] = np.where(ok, act, 0)
            return out
        return decide_slot(env, choose, self.observation)
