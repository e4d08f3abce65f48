"""params.yaml -> typed, validated objects.

The only module that reads YAML. Every model forbids unknown keys, and any problem (unknown key,
wrong type, impossible value) is raised as :class:`ConfigError` whose message names the dotted
key and what is allowed, e.g. ``scenario.n_uavs: must be >= 1, got -2``.
"""
from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Annotated, Any, Literal, Mapping

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

__all__ = ["ConfigError", "Params", "Scenario", "Training", "load_params", "parse_params",
           "learner_params",
           "with_overrides", "params_from", "ASSIGNERS"]

ASSIGNERS = ("vcg", "paper-greedy", "nearest", "gm-sp", "mu-so", "lb-rbo")


class ConfigError(ValueError):
    """A params.yaml problem, with the dotted key it concerns."""


class Strict(BaseModel):
    # frozen: a Params object can be shared between envs and notebooks without surprises.
    model_config = ConfigDict(extra="forbid", frozen=True, strict=False)


Positive = Field(gt=0)


# --- scenario -------------------------------------------------------------------------------
class Area(Strict):
    x: float
    y: float
    radius: float = Field(gt=0)
    backlog: int = Field(ge=0)
    arrival_rate: float = Field(ge=0)


class GroundStation(Strict):
    x: float
    y: float
    height: float = Field(ge=0)


class AerialStation(Strict):
    x: float
    y: float
    altitude: float = Field(gt=0)


class Task(Strict):
    size_mean_mbit: float = Field(gt=0)
    size_rel_halfwidth: float = Field(ge=0, lt=1)
    cycles_per_bit: float = Field(gt=0)
    deadline_slots_min: int = Field(ge=1)
    deadline_slots_max: int = Field(ge=1)
    # Bursty arrivals (model.md §2): each area is busy (rate lambda r) or calm (lambda (2 - r))
    # and switches with this probability every slot; r = 1 is plain Poisson at lambda.
    burst_ratio: float = Field(ge=1, le=2)
    burst_switch: float = Field(gt=0, le=1)

    @model_validator(mode="after")
    def _deadline_order(self) -> "Task":
        if self.deadline_slots_max < self.deadline_slots_min:
            raise ValueError(
                f"deadline_slots_max must be >= deadline_slots_min ({self.deadline_slots_min}),"
                f" got {self.deadline_slots_max}"
            )
        return self


class Cpu(Strict):
    uav_hz: float = Field(gt=0)
    tbs_hz: float = Field(gt=0)
    abs_hz: float = Field(gt=0)
    kappa_uav: float = Field(ge=0)
    kappa_tbs: float = Field(ge=0)
    kappa_abs: float = Field(ge=0)


class Channel(Strict):
    carrier_hz: float = Field(gt=0)
    bandwidth_hz: float = Field(gt=0)
    noise_dbm: float
    tx_power_w: float = Field(gt=0)
    g0_db: float
    los_a: float = Field(gt=0)
    los_b: float = Field(gt=0)
    zeta_los_db: float
    zeta_nlos_db: float


class Flight(Strict):
    mass_kg: float = Field(gt=0)
    gravity: float = Field(gt=0)
    propeller_radius_m: float = Field(gt=0)
    n_propellers: int = Field(ge=1)
    air_density: float = Field(gt=0)
    v_max: float = Field(gt=0)
    p_max_w: float = Field(ge=0)
    p_stop_w: float = Field(ge=0)


class Reward(Strict):
    alpha: float = Field(ge=0)
    gamma: float = Field(ge=0)


class Assignment(Strict):
    """Large-timescale settings: the auction's weights and the baselines' assignment scores."""
    gamma1: float = Field(ge=0)     # weight of estimated energy (a cost: model.md §8)
    gamma2: float = Field(ge=0)     # weight of estimated successful tasks
    beta: float = Field(gt=0)       # bid scale (Eq. 33)
    capacity: int | None = Field(default=None, ge=1)   # UAV places per area; None = n_uavs
    horizon_epochs: int = Field(ge=1)   # epochs the estimate looks ahead (model.md §8)
    mu_so_w_proximity: float = Field(ge=0)
    mu_so_w_urgency: float = Field(ge=0)


class Scenario(Strict):
    region_m: float = Field(gt=0)
    uav_altitude_m: float = Field(gt=0)
    n_uavs: int = Field(ge=1)
    slots: int = Field(ge=1)
    slot_s: float = Field(gt=0)
    epoch_slots: int = Field(ge=1)
    k_pull: int = Field(ge=1)
    uav_range_m: float = Field(ge=0)
    assigner: Literal[ASSIGNERS] = "vcg"  # type: ignore[valid-type]
    areas: tuple[Area, ...] = Field(min_length=1)
    tbs: tuple[GroundStation, ...] = Field(min_length=1)
    abs: AerialStation
    task: Task
    cpu: Cpu
    channel: Channel
    flight: Flight
    reward: Reward
    assignment: Assignment

    @model_validator(mode="after")
    def _inside_region(self) -> "Scenario":
        for kind, items in (("areas", self.areas), ("tbs", self.tbs), ("abs", (self.abs,))):
            for i, it in enumerate(items):
                for axis in ("x", "y"):
                    v = getattr(it, axis)
                    if not 0.0 <= v <= self.region_m:
                        where = f"{kind}[{i}].{axis}" if kind != "abs" else f"abs.{axis}"
                        raise ValueError(f"{where} must be in [0, region_m={self.region_m}], got {v}")
        return self

    # Derived quantities used everywhere; kept here so there is one definition.
    @property
    def n_areas(self) -> int:
        return len(self.areas)

    @property
    def n_tbs(self) -> int:
        return len(self.tbs)

    @property
    def n_nodes(self) -> int:
        """Compute nodes: U UAV CPUs, then the TBSs, then the ABS."""
        return self.n_uavs + self.n_tbs + 1

    @property
    def n_dest(self) -> int:
        """Destinations per task: 0 = local, 1..U-1 the other UAVs, then TBSs, then ABS."""
        return self.n_nodes


# --- methods --------------------------------------------------------------------------------
class MuSo(Strict):
    tbs_distance_m: float = Field(gt=0)


class RandomMixP(Strict):
    p_local: tuple[float, ...] = Field(min_length=1)   # candidates, chosen on validation episodes

    @field_validator("p_local")
    @classmethod
    def _probabilities(cls, v):
        if any(not 0.0 <= p <= 1.0 for p in v):
            raise ValueError(f"each must be a probability in [0, 1], got {list(v)}")
        return v


class ObsRuleSearch(Strict):
    """obs-rule's weight search on the validation episodes (lain.obs_rule.best_obs_rule)."""
    random_candidates: int = Field(ge=0)   # random unit directions scored beside the hand rules
    rounds: int = Field(ge=0)              # coordinate-refinement rounds around the best
    step: float = Field(gt=0)              # first refinement step on unit-norm weights
    seed: int = Field(ge=0)                # the random directions' seed


class Baselines(Strict):
    mu_so: MuSo
    random_mix: RandomMixP
    obs_rule: ObsRuleSearch


class Training(Strict):
    n_envs: int = Field(ge=1)
    total_env_steps: int = Field(ge=1)
    ppo_epochs: int = Field(ge=1)
    minibatch_size: int = Field(ge=1)
    clip: float = Field(gt=0)
    gamma: float = Field(gt=0, le=1)
    gae_lambda: float = Field(ge=0, le=1)
    entropy_coef: float = Field(ge=0)
    actor_lr: float = Field(gt=0)
    critic_lr: float = Field(gt=0)
    hidden: int = Field(ge=1)
    activation: Literal["tanh", "relu", "sigmoid", "selu", "leaky_relu"]
    latent_dim: int = Field(ge=1)
    diffusion_steps: int = Field(ge=1)
    diffusion_loss_weight: float = Field(ge=0)
    max_grad_norm: float = Field(gt=0)
    huber_delta: float = Field(gt=0)
    value_norm: bool
    # One decision is one pulled task (model.md §10), decided in sub-steps: every UAV's j-th
    # task of a slot together, in the order the nodes admit them, each seeing its task and per
    # destination what the slot's earlier admissions left there.
    substep_gamma: float = Field(default=0.0, ge=0, le=1)   # discount between one slot's decisions
    # Whose reward a decision is credited with (model.md §10): agent = each UAV's own (the
    # paper's R_n), the critic one value per agent; team = the mean over the agents, one value.
    credit: Literal["team", "agent"] = "agent"
    # What a decision sees (model.md §10): paper = the raw quantities of Eq. 36 (rates,
    # distances, queues, CPU speeds, the task); derived = what the env's completion and
    # admission formulas say each destination would give (upload at the share, slack, ...).
    observation: Literal["paper", "derived"] = "paper"
    checkpoint_every_updates: int = Field(ge=1)
    eval_every_updates: int = Field(default=0, ge=0)   # validation curve every N updates; 0: none
    torch_threads: int = Field(ge=1)
    device: Literal["cpu", "cuda", "auto"]
    # Each learner's own settings over the ones above, e.g. {dhappo: {credit: team}}: what was
    # chosen on the validation episodes for that learner (learner_params applies them).
    by_method: dict[Literal["happo", "dhappo"], dict[str, Any]] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _by_method_keys(self) -> "Training":
        allowed = sorted(k for k in type(self).model_fields if k != "by_method")
        for method, own in self.by_method.items():
            unknown = sorted(set(own) - set(allowed))
            if unknown:
                raise ValueError(f"by_method.{method}: unknown {unknown}; allowed: {allowed}")
            try:
                type(self).model_validate({**self.model_dump(), **own, "by_method": {}})
            except ValidationError as exc:
                e = exc.errors()[0]
                where = ".".join(str(x) for x in e["loc"])
                raise ValueError(f"by_method.{method}.{where}: {e['msg']}") from None
        return self

    def for_method(self, method: str) -> "Training":
        """These settings as `method` trains with them: its by_method entries applied (and
        by_method emptied, so that what a run records is what it used)."""
        own = self.by_method.get(method, {})
        return type(self).model_validate({**self.model_dump(), **own, "by_method": {}})


class Evaluation(Strict):
    seed: int = Field(ge=0)          # test episodes' seed (Figs. 5-7), apart from training seeds
    validation_seed: int = Field(ge=0)   # validation episodes: choices are made here, never on seed
    episodes: int = Field(ge=1)      # episodes per (method, setting)

    @model_validator(mode="after")
    def _apart(self) -> "Evaluation":
        if self.validation_seed == self.seed:
            raise ValueError("validation_seed: must differ from seed (the test episodes)")
        return self


class Sweep(Strict):
    key: str                         # dotted scenario key the sweep varies
    label: str                       # axis label
    values: tuple[float, ...] = Field(min_length=1)
    default: float                   # the value of the default scenario


class Variant(Strict):
    """A Fig. 4 D-HAPPO training variant: the panel it belongs to and its overrides."""
    panel: Literal["activation", "actor_lr", "hidden", "latent_dim"]
    overrides: dict[str, Any]


class BudgetStudy(Strict):
    """The budget study (lain.experiments.budget_keep): HAPPO and D-HAPPO on the default setting
    alone, one run per seed trained to the largest factor times training.total_env_steps, its
    checkpoint kept at every factor's update count."""
    factors: tuple[Annotated[int, Field(ge=1)], ...] = (1,)

    @model_validator(mode="after")
    def _increasing(self) -> "BudgetStudy":
        f = self.factors
        if not f or list(f) != sorted(set(f)):
            raise ValueError(f"factors: distinct and increasing, got {list(f)}")
        return self


class Experiments(Strict):
    seeds: tuple[int, ...] = Field(min_length=1)       # training seeds per (method, setting)
    fig4: dict[str, Variant] = Field(default_factory=dict)
    fig4_variants: tuple[str, ...] = ()                  # which fig4 entries the profile trains
    parallel_runs: int = Field(default=1, ge=1)          # Fig. 4 seeds trained at once
    # env-steps of a policy trained over several settings (lain.experiments.policy_params)
    shared_env_steps: int = Field(default=3000, ge=1)
    # env-steps of a run on the derived per-task features (the train_derived stage)
    derived_env_steps: int = Field(default=3000, ge=1)
    # Each trained policy's own settings per learner, over training and training.by_method:
    # {policy: {learner: {training key: value, budget_scale: x}}}; budget_scale multiplies the
    # env-steps the policy would train for otherwise (lain.experiments.policy_params). A policy
    # is named as its setting (`default`, `fig5_8`); checked against the sweeps in Params.
    by_policy: dict[str, dict[Literal["happo", "dhappo"], dict[str, Any]]] = Field(
        default_factory=dict)
    # setting: one policy per setting of Figs. 5-7; uav_count: one policy per number of UAVs
    # (the only setting key that changes the observation and action sizes), trained over every
    # setting with that count (lain.experiments.policy_settings)
    policy_per: Literal["setting", "uav_count"] = "setting"
    budget_study: BudgetStudy = Field(default_factory=BudgetStudy)

    @model_validator(mode="after")
    def _variants_exist(self) -> "Experiments":
        unknown = [v for v in self.fig4_variants if v not in self.fig4]
        if unknown:
            raise ValueError(f"fig4_variants: unknown {unknown}; allowed: {sorted(self.fig4)}")
        return self


class Shift(Strict):
    """One evaluation-only change of the default scenario (model.md §11, the robustness claim):
    every area's arrival rate and the bandwidth times a factor, and the layout (task areas and
    stations) rotated about the region's centre. Played by checkpoints trained without it."""
    arrival_rate_factor: float = Field(default=1.0, gt=0)
    bandwidth_factor: float = Field(default=1.0, gt=0)
    rotate_deg: float = 0.0

    @model_validator(mode="after")
    def _changes_something(self) -> "Shift":
        if (self.arrival_rate_factor, self.bandwidth_factor, self.rotate_deg % 360) == (1, 1, 0):
            raise ValueError("changes nothing: set arrival_rate_factor, bandwidth_factor (not "
                             "1) or rotate_deg (not a multiple of 360)")
        return self


class Robustness(Strict):
    """The shifted conditions the default policy's checkpoints are played on (lain.robustness);
    none may be a scenario any run trains on (checked there)."""
    shifts: dict[str, Shift] = Field(default_factory=dict)


class Diversity(Strict):
    """The decision-diversity measure (lain.tools.latent.policy_diversity): latents drawn per
    decision for D-HAPPO's mixture, and the seed of those draws."""
    latent_draws: int = Field(default=32, ge=1)
    seed: int = Field(default=0, ge=0)


class Params(Strict):
    scenario: Scenario
    baselines: Baselines
    training: Training
    evaluation: Evaluation
    experiments: Experiments
    robustness: Robustness = Field(default_factory=Robustness)
    diversity: Diversity = Field(default_factory=Diversity)
    sweeps: dict[str, Sweep] = Field(default_factory=dict)
    profiles: dict[str, dict[str, Any]] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _sweep_keys_exist(self) -> "Params":
        for name, sw in self.sweeps.items():
            node: Any = self.model_dump()
            for part in sw.key.split("."):
                if not isinstance(node, dict) or part not in node:
                    raise ValueError(f"sweeps.{name}.key: {sw.key!r} is not a parameter")
                node = node[part]
        return self

    @model_validator(mode="after")
    def _by_policy_entries(self) -> "Params":
        for policy, learners in self.experiments.by_policy.items():
            _check_policy_name(self, policy)
            for method, own in learners.items():
                _check_policy_own(self.training, f"experiments.by_policy.{policy}.{method}", method,
                                  own)
        return self

    def sweep_setting(self, sweep: str, value: float) -> "Params":
        """These params with one sweep's key set to `value` (validated like any override)."""
        return with_overrides(self, {self.sweeps[sweep].key: value})


BUDGET_SCALE = "budget_scale"    # the one experiments.by_policy key that is not a training key


def _check_policy_name(params: Params, policy: str) -> None:
    """A policy is named as the setting it is trained on: `default` or `<sweep>_<value>`; with
    experiments.policy_per uav_count only a sweep of scenario.n_uavs has policies of its own
    (the other settings are played by the policy of their UAV count). A name of a policy the
    profile does not train (say fig5_8 when fig5's values leave 8 out) applies to nothing."""
    if policy == "default":
        return
    sweep, _, value = policy.partition("_")
    own = {name for name, sw in params.sweeps.items()
           if params.experiments.policy_per == "setting" or sw.key == "scenario.n_uavs"}
    try:
        ok = sweep in own and math.isfinite(float(value))
    except ValueError:
        ok = False
    if not ok:
        names = ", ".join(f"{n}_<value>" for n in sorted(own))
        raise ValueError(f"experiments.by_policy.{policy}: unknown policy; allowed: default"
                         f"{', ' + names if names else ''} (experiments.policy_per: "
                         f"{params.experiments.policy_per})")


def _check_policy_own(training: "Training", where: str, method: str, own: Mapping[str, Any]
                      ) -> None:
    """One learner's entry of a policy: training keys (validated as that learner's settings
    with them applied) and budget_scale, a positive multiple."""
    allowed = sorted([*(k for k in Training.model_fields if k != "by_method"), BUDGET_SCALE])
    unknown = sorted(set(own) - set(allowed))
    if unknown:
        raise ValueError(f"{where}: unknown {unknown}; allowed: {allowed}")
    scale = own.get(BUDGET_SCALE, 1.0)
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not scale > 0:
        raise ValueError(f"{where}.{BUDGET_SCALE}: must be a number greater than 0, got {scale!r}")
    keys = {k: v for k, v in own.items() if k != BUDGET_SCALE}
    try:
        Training.model_validate({**training.for_method(method).model_dump(), **keys})
    except ValidationError as exc:
        e = exc.errors()[0]
        raise ValueError(f"{where}.{'.'.join(str(x) for x in e['loc'])}: {e['msg']}") from None


# --- loading and error messages --------------------------------------------------------------
def _dotted(loc: tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


def _model_at(model: type[BaseModel], loc: tuple[Any, ...]) -> type[BaseModel] | None:
    """The pydantic model that owns the field at `loc` (for listing allowed keys)."""
    cur: Any = model
    keyed = False                        # the part before was a dict of models: this is its key
    for part in loc:
        if isinstance(part, int) or keyed:
            keyed = False
            continue
        field = getattr(cur, "model_fields", {}).get(part)
        if field is None:
            return None
        ann = field.annotation
        args = getattr(ann, "__args__", ())
        cand = [a for a in (ann, *args) if isinstance(a, type) and issubclass(a, BaseModel)]
        if not cand:
            return None
        cur, keyed = cand[0], getattr(ann, "__origin__", None) is dict
    return cur


def _message(model: type[BaseModel], err: Mapping[str, Any]) -> str:
    loc = tuple(err["loc"])
    kind, ctx, got = err["type"], err.get("ctx", {}), err.get("input")
    key = _dotted(loc)
    if kind == "extra_forbidden":
        owner = _model_at(model, loc[:-1])
        allowed = ", ".join(owner.model_fields) if owner else "?"
        return f"{key}: unknown key; allowed keys here: {allowed}"
    if kind == "missing":
        return f"{key}: required key is missing"
    bounds = {"greater_than_equal": ">=", "greater_than": ">", "less_than_equal": "<=",
              "less_than": "<"}
    if kind in bounds:
        bound = next(iter(ctx.values()))
        return f"{key}: must be {bounds[kind]} {bound}, got {got!r}"
    if kind in ("float_parsing", "float_type", "int_parsing", "int_type", "int_from_float"):
        what = "an integer" if kind.startswith("int") else "a number"
        return f"{key}: must be {what}, got {got!r}"
    if kind == "literal_error":
        return f"{key}: must be one of {ctx.get('expected')}, got {got!r}"
    if kind == "too_short":
        return f"{key}: must have at least {ctx.get('min_length')} item(s), got {got!r}"
    if kind == "value_error":
        return f"{key}: {str(ctx.get('error', err['msg']))}" if key else str(ctx.get("error"))
    return f"{key}: {err['msg']}, got {got!r}"


def parse_params(raw: Mapping[str, Any]) -> Params:
    """Validate a plain dict (as read from params.yaml) into Params, or raise ConfigError."""
    if not isinstance(raw, Mapping):
        raise ConfigError(f"params: the top level must be a mapping, got {type(raw).__name__}")
    try:
        return Params.model_validate(dict(raw))
    except ValidationError as exc:
        lines = [_message(Params, e) for e in exc.errors()]
        raise ConfigError("; ".join(lines)) from None


def _apply_dotted(raw: dict[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(raw)
    for dotted, value in overrides.items():
        parts = dotted.split(".")
        node = out
        for i, part in enumerate(parts[:-1]):
            if not isinstance(node, dict) or part not in node:
                raise ConfigError(f"{'.'.join(parts[:i + 1])}: unknown key in override {dotted!r}")
            node = node[part]
        if not isinstance(node, dict) or parts[-1] not in node:
            raise ConfigError(f"{dotted}: unknown key in override")
        node[parts[-1]] = value
    return out


def learner_params(params: Params, method: str) -> Params:
    """`params` with training as `method` trains (Training.for_method)."""
    if not params.training.by_method:
        return params
    return params.model_copy(update={"training": params.training.for_method(method)})


def with_overrides(params: Params, overrides: Mapping[str, Any] | None = None) -> Params:
    """A copy of `params` with dotted-key overrides, e.g. {"scenario.n_uavs": 4}; validated.
    A training key set here wins over a learner's or a policy's own setting of it
    (training.by_method, experiments.by_policy): the override is what the caller asked every
    learner to train with."""
    if not overrides:
        return params
    raw = _apply_dotted(params.model_dump(mode="python"), overrides)
    keys = {k.split(".", 1)[1] for k in overrides
            if k.startswith("training.") and not k.startswith("training.by_method")}
    if keys:
        for own in _own_settings(raw):
            for key in keys & set(own):
                del own[key]
    return parse_params(raw)


def _own_settings(raw: Mapping[str, Any]) -> list[dict]:
    """Every learner's own settings in a raw params dict: training.by_method's entries and
    experiments.by_policy's (those that are dicts; the rest is left to validation)."""
    def section(name):
        node = raw.get(name)
        return node if isinstance(node, dict) else {}
    found = list((section("training").get("by_method") or {}).values())
    for learners in (section("experiments").get("by_policy") or {}).values():
        found.extend((learners or {}).values() if isinstance(learners, dict) else ())
    return [own for own in found if isinstance(own, dict)]


def parse_overrides(items: list[str] | tuple[str, ...]) -> dict[str, Any]:
    """Command-line overrides ["training.minibatch_size=2048", ...] -> {dotted key: YAML value}
    (validated later, by with_overrides)."""
    out: dict[str, Any] = {}
    for kv in items:
        key, sep, value = kv.partition("=")
        if not sep or not key:
            raise ConfigError(f"override {kv!r}: expected key=value, e.g. training.minibatch_size=2048")
        out[key] = yaml.safe_load(value)
    return out


def _flat_profile(profile: Mapping[str, Any], raw: Any, prefix: str = "") -> dict[str, Any]:
    """A profile's overrides as dotted keys. Nested entries (`training: {total_env_steps: N}`,
    which `dvc exp run -S profiles.P.training.total_env_steps=N` writes) become dotted keys down
    to a value that is not a mapping of plain keys of a mapping in params: a mapping whose keys
    are dotted (a Fig. 4 variant's overrides) or that params does not hold stays one value.
    Where both give a key, the nested entry wins (it is the one `dvc exp run -S` just set)."""
    dotted: dict[str, Any] = {}
    nested: dict[str, Any] = {}
    for key, value in profile.items():
        node = raw.get(key) if isinstance(raw, dict) and "." not in str(key) else None
        if (isinstance(value, dict) and isinstance(node, dict) and value
                and not any("." in str(k) for k in value)):
            nested.update(_flat_profile(value, node, f"{prefix}{key}."))
        else:
            dotted[f"{prefix}{key}"] = value
    return {**dotted, **nested}


def load_params(path: str | Path = "params.yaml", overrides: Mapping[str, Any] | None = None,
                profile: str | None = None) -> Params:
    """Read params.yaml; then a profile's overrides (if named), then explicit overrides."""
    path = Path(path)
    if not path.exists():
        raise ConfigError(f"params: file not found: {path}")
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"params: {path} is not valid YAML: {exc}") from None
    params = parse_params(raw or {})
    if profile is not None:
        if profile not in params.profiles:
            raise ConfigError(f"profile: must be one of {sorted(params.profiles)}, got {profile!r}")
        params = with_overrides(params, _flat_profile(params.profiles[profile] or {},
                                                      params.model_dump(mode="python")))
    return with_overrides(params, overrides)


def project_root(start: str | Path | None = None) -> Path:
    """The nearest folder at or above `start` (default: cwd) holding params.yaml and dvc.yaml.

    Notebooks chdir there first, so they run the same from notebooks/ (nbval, Jupyter) and
    from the project root (papermill --cwd .)."""
    here = Path(start or Path.cwd()).resolve()
    for d in (here, *here.parents):
        if (d / "params.yaml").exists() and (d / "dvc.yaml").exists():
            return d
    raise ConfigError(f"params: no params.yaml with a dvc.yaml beside it at or above {here}")


def main(argv: list[str] | None = None) -> int:
    """`python -m lain.config [--params FILE] [--profile P]`: validate params.yaml, printing
    the ConfigError message on failure (the pipeline's first stage is lain.resolve, which
    validates the same way and then writes the resolved configuration)."""
    import argparse
    import sys

    ap = argparse.ArgumentParser(prog="python -m lain.config")
    ap.add_argument("--params", default="params.yaml")
    ap.add_argument("--profile", default=None)
    args = ap.parse_args(argv)
    try:
        load_params(args.params, profile=args.profile)
    except ConfigError as exc:
        print(f"ConfigError: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())


def params_from(params: "Params | str | Path | None" = None, **overrides: Any) -> Params:
    """Params for an env made by keyword (lain.pz): a Params object, a params.yaml path, or None
    for params.yaml in the current directory; `overrides` dotted keys with `__` for the dots,
    e.g. scenario__n_uavs=2 (validated: a bad value raises ConfigError)."""
    if params is None:
        params = load_params()
    elif isinstance(params, (str, Path)):
        params = load_params(params)
    elif not isinstance(params, Params):
        raise TypeError(f"params: expected Params, a path or None, got {type(params).__name__}")
    return with_overrides(params, {k.replace("__", "."): v for k, v in overrides.items()})
