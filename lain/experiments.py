"""The experiment grid: which runs a profile trains, their parameters and where they live.

A *setting* is a scenario of Figs. 5-7: `default`, or one sweep value, named
`<sweep>_<value>` (e.g. `fig5_2`, `fig6_0.3`); a sweep value equal to the default scenario's is
the `default` setting. A *variant* is a Fig. 4 D-HAPPO training change (params.yaml
`experiments.fig4`). A *policy* is a trained setting: the setting whose name its checkpoints
carry (models/<method>/<policy>/<seed>). With `experiments.policy_per: setting` (the paper's
reading, "train and evaluate under each configuration") every setting is a policy. With
`uav_count` one policy serves every setting of the same number of UAVs (the only key that
changes the observation and action sizes) and is trained over all of them in turn: `default`
serves the default scenario and every Fig. 6 and Fig. 7 point, `fig5_N` the N-UAV point.

The grid only: the train notebook reads it, so it imports nothing of the evaluation. Playing
the trained runs and reading them back (curves, results/) is lain.results.
"""
from __future__ import annotations

import math
from pathlib import Path

import yaml

from lain.atomic import write_text
from lain.config import (BUDGET_SCALE, ConfigError, Params, Scenario, learner_params,
                         load_params, with_overrides)

MODELS = Path("models")
# What learning curves are drawn and judged on: the reward of the deterministic policy on the
# fixed validation episodes (curve.csv's val_ columns, written every eval_every_updates), not the
# training episodes, whose load varies from update to update and seed to seed.
CURVE_Y = "val_episode_reward"


def _slug(value: float) -> str:
    return f"{value:.10g}"


def setting_name(params: Params, sweep: str, value: float) -> str:
    sw = params.sweeps[sweep]
    return "default" if float(value) == float(sw.default) else f"{sweep}_{_slug(value)}"


def setting_value(params: Params, sweep: str, setting: str) -> float:
    for v in params.sweeps[sweep].values:
        if setting_name(params, sweep, v) == setting:
            return float(v)
    raise ConfigError(f"setting: {setting!r} is not a value of sweep {sweep!r} in this profile")


def point_name(params: Params, sweep: str, value: float) -> str:
    """One point of a sweep (an evaluate stage): `fig6-0.3`, `fig5-default`."""
    return f"{sweep}-{setting_name(params, sweep, value).removeprefix(sweep + '_')}"


def points(params: Params) -> dict[str, dict]:
    """Every sweep point of the profile: {point: {sweep, setting, x, key}}."""
    owners = _policy_map(params)
    return {point_name(params, sweep, v):
            {"sweep": sweep, "setting": setting_name(params, sweep, v), "x": float(v),
             "key": sw.key, "policy": owners[setting_name(params, sweep, v)]}
            for sweep, sw in params.sweeps.items() for v in sw.values}


def settings(params: Params) -> list[str]:
    """Every setting the profile's sweeps need, `default` first."""
    names = ["default"]
    for sweep, sw in params.sweeps.items():
        for v in sw.values:
            n = setting_name(params, sweep, v)
            if n not in names:
                names.append(n)
    return names


def policy_of(params: Params, setting: str) -> str:
    """The policy (a trained setting) whose checkpoints play `setting`."""
    return _policy_map(params)[_known_setting(params, setting)]


def policies(params: Params) -> list[str]:
    """Every policy the profile trains, `default` first (the train stages' settings)."""
    return list(dict.fromkeys(_policy_map(params).values()))


def policy_settings(params: Params, policy: str) -> list[str]:
    """The settings `policy` is trained over and plays, its own first."""
    owners = _policy_map(params)
    if policy not in owners.values():
        raise ConfigError(f"setting: {policy!r} is not a trained setting of this profile "
                          f"(experiments.policy_per: {params.experiments.policy_per}); "
                          f"allowed: {', '.join(policies(params))}")
    return [s for s, p in owners.items() if p == policy]


def training_scenarios(params: Params, policy: str) -> list[Scenario]:
    """The scenarios `policy` is trained over, in the order its updates take them."""
    return [setting_params(params, s).scenario for s in policy_settings(params, policy)]


def _known_setting(params: Params, setting: str) -> str:
    if setting not in settings(params):
        raise ConfigError(f"setting: unknown {setting!r}; allowed: {', '.join(settings(params))}")
    return setting


def _policy_map(params: Params) -> dict[str, str]:
    """{setting: its policy}: itself, or (policy_per: uav_count) the first setting, in
    settings() order, with the same number of UAVs."""
    names = settings(params)
    if params.experiments.policy_per == "setting":
        return {s: s for s in names}
    first: dict[int, str] = {}
    out = {}
    for s in names:
        n = setting_params(params, s).scenario.n_uavs
        out[s] = first.setdefault(n, s)
    return out


def setting_params(params: Params, setting: str) -> Params:
    """Params of one setting (a sweep value applied to the default scenario)."""
    if setting == "default":
        return params
    sweep, _, value = setting.partition("_")
    if sweep not in params.sweeps:
        raise ConfigError(f"setting: unknown {setting!r}; allowed: {', '.join(settings(params))}")
    return params.sweep_setting(sweep, float(value))


FIG4_DEFAULT = "default"   # Fig. 4's run of the default D-HAPPO, trained as its variants are


def fig4_runs(params: Params) -> list[str]:
    """The Fig. 4 runs of the profile: its default D-HAPPO first, then every variant."""
    return [FIG4_DEFAULT, *params.experiments.fig4_variants]


def variant_params(params: Params, variant: str) -> Params:
    """Params of one Fig. 4 run: D-HAPPO on the default setting, trained on it alone (for
    training.total_env_steps), with the variant's training overrides (none for `default`; a
    key a variant sets wins over D-HAPPO's own setting of it, as every override does)."""
    fig4 = params.experiments.fig4
    if variant != FIG4_DEFAULT and variant not in fig4:
        raise ConfigError(f"variant: unknown {variant!r}; allowed: default, {', '.join(fig4)}")
    return with_overrides(params, {} if variant == FIG4_DEFAULT else fig4[variant].overrides)


LEARNERS = ("happo", "dhappo")         # the learned methods (lain.marl.train.METHODS)
BUDGET_METHODS = LEARNERS              # the budget study's learners


def _steps_per_update(params: Params, method: str) -> int:
    p = learner_params(params, method)
    return p.training.n_envs * p.scenario.slots


def budget_base_updates(params: Params, method: str) -> int:
    """The updates of a run at the default budget (training.total_env_steps): the 1x of the
    budget study."""
    return math.ceil(params.training.total_env_steps / _steps_per_update(params, method))


def budget_keep(params: Params, method: str) -> dict[int, int]:
    """The budget study's kept checkpoints of `method`: {update: env_steps}, one per factor of
    experiments.budget_study.factors (factor x the default budget's updates)."""
    base, steps = budget_base_updates(params, method), _steps_per_update(params, method)
    return {f * base: f * base * steps for f in params.experiments.budget_study.factors}


def budget_params(params: Params, method: str) -> Params:
    """Params of a budget study run: the Fig. 4 default run's (D-HAPPO's or HAPPO's shipped
    settings on the default setting alone), trained to the largest factor's update count (a
    whole number of updates, so that every kept update is one the run reaches)."""
    last = max(budget_keep(params, method))
    return with_overrides(variant_params(params, FIG4_DEFAULT),
                          {"training.total_env_steps": last * _steps_per_update(params, method)})


def policy_params(params: Params, policy: str, method: str) -> Params:
    """Params of `method`'s train runs of one policy, as it trains: its setting's, for
    training.total_env_steps when it is trained on that setting alone or
    experiments.shared_env_steps when it is trained over several (one policy per UAV count: the
    six-UAV policy, over ten settings in turn); the learner's own settings (training.by_method)
    applied, then the policy's own for that learner (experiments.by_policy: its training keys,
    then budget_scale times the env-steps)."""
    p = setting_params(params, policy)
    if len(policy_settings(params, policy)) > 1:
        p = with_overrides(p, {"training.total_env_steps": params.experiments.shared_env_steps})
    own = dict(params.experiments.by_policy.get(policy, {}).get(method, {}))
    scale = own.pop(BUDGET_SCALE, 1.0)
    p = learner_params(with_overrides(p, {f"training.{k}": v for k, v in own.items()}), method)
    if scale != 1.0:
        steps = max(1, round(p.training.total_env_steps * scale))
        p = with_overrides(p, {"training.total_env_steps": steps})
    return p


def derived_params(params: Params, method: str) -> Params:
    """Params of `method`'s run on the derived per-task features (the train_derived stage): the
    default policy's, training.observation derived, for experiments.derived_env_steps
    env-steps."""
    return with_overrides(policy_params(params, "default", method),
                          {"training.observation": "derived",
                           "training.total_env_steps": params.experiments.derived_env_steps})


def profile_content(profile: str, params_path: str | Path = "params.yaml") -> dict:
    """What profile.yaml holds for `profile`: its name and the lists dvc.yaml's matrix and
    foreach stages expand (lain.resolve checks the file against it)."""
    params = load_params(params_path, profile=profile)
    return {"profile": profile, "settings": settings(params), "policies": policies(params),
            "seeds": list(params.experiments.seeds),
            "fig4_variants": fig4_runs(params),
            "points": {k: {"sweep": p["sweep"], "setting": p["setting"], "policy": p["policy"]}
                       for k, p in points(params).items()}}


def write_profile(profile: str, params_path: str | Path = "params.yaml",
                  out: str | Path = "profile.yaml") -> dict:
    """profile.yaml for dvc.yaml: the profile's name and the lists its matrix stages expand."""
    content = profile_content(profile, params_path)
    text = ("# Generated by `make repro PROFILE=...` (python -m lain.experiments PROFILE) from "
            "params.yaml.\n" + yaml.safe_dump(content, sort_keys=False))
    out = Path(out)
    if not out.exists() or out.read_text() != text:
        write_text(out, text)
    return content


if __name__ == "__main__":
    import sys

    try:
        write_profile(sys.argv[1] if len(sys.argv) > 1 else "default")
    except ConfigError as exc:
        print(f"ConfigError: {exc}", file=sys.stderr)
        raise SystemExit(1)
