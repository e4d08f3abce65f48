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
"""
from __future__ import annotations

from pathlib import Path

import yaml

from lain.atomic import write_text
from lain.config import ConfigError, Params, Scenario, load_params, with_overrides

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
    training.total_env_steps), with the variant's training overrides (none for `default`)."""
    fig4 = params.experiments.fig4
    if variant != FIG4_DEFAULT and variant not in fig4:
        raise ConfigError(f"variant: unknown {variant!r}; allowed: default, {', '.join(fig4)}")
    return with_overrides(params, {} if variant == FIG4_DEFAULT else fig4[variant].overrides)


def policy_params(params: Params, policy: str) -> Params:
    """Params of one policy's train runs: its setting's, for training.total_env_steps when it
    is trained on that setting alone (times experiments.budget_scale_by_uavs of its number of
    UAVs, if listed there), or experiments.shared_env_steps when it is trained over several (one
    policy per UAV count: the six-UAV policy, over ten settings in turn)."""
    p = setting_params(params, policy)
    if len(policy_settings(params, policy)) > 1:
        return with_overrides(p, {"training.total_env_steps": params.experiments.shared_env_steps})
    scale = params.experiments.budget_scale_by_uavs.get(p.scenario.n_uavs, 1.0)
    if scale != 1.0:
        steps = max(1, round(p.training.total_env_steps * scale))
        p = with_overrides(p, {"training.total_env_steps": steps})
    return p


def derived_params(params: Params) -> Params:
    """Params of a run on the derived per-task features (the train_derived stage): the default
    policy's, training.observation derived, for experiments.derived_env_steps env-steps."""
    return with_overrides(policy_params(params, "default"),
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


# --- reading the runs back -------------------------------------------------------------------
PANEL_KEY = {"activation": "activation", "actor_lr": "actor_lr", "hidden": "hidden",
             "latent_dim": "latent_dim"}


def _curves(folder: Path, seeds) -> list:
    """The validated rows of each seed's curve.csv (see CURVE_Y)."""
    import pandas as pd
    out = []
    for s in seeds:
        f = folder / str(s) / "curve.csv"
        if f.exists():
            c = pd.read_csv(f)
            c = c[c[CURVE_Y].notna()].reset_index(drop=True) if CURVE_Y in c else c[:0]
            c.attrs["seed"] = int(s)                     # what paired comparisons match on
            out.append(c)
    return out


def curve_groups(params: Params, models_dir: str | Path = MODELS):
    """Training curves over seeds at the default setting: {"happo": [...], "dhappo": [...],
    "<learner>-derived": [...]} (models/<method>/default), and Fig. 4's runs by name ("default"
    and the variants: models/fig4/<name>); and the Fig. 4 panels: {panel: {run: the value it
    sets, e.g. "relu"}}, the default run first in every panel."""
    models = Path(models_dir)
    seeds = params.experiments.seeds
    from lain.methods import names
    curves = {m: _curves(models / m / "default", seeds) for m in sorted(names("learned"))}
    panels: dict[str, dict[str, str]] = {p: {} for p in PANEL_KEY}
    for run in fig4_runs(params):
        curves[run] = _curves(models / "fig4" / run, seeds)
        where = PANEL_KEY if run == FIG4_DEFAULT else (params.experiments.fig4[run].panel,)
        for panel in where:
            panels[panel][run] = _panel_value(variant_params(params, run), panel)
    return curves, panels


def policy_curves(params: Params, models_dir: str | Path = MODELS
                  ) -> dict[tuple[str, str], list]:
    """Every trained policy's validation curves over seeds: {(method, policy): [...]} for HAPPO
    and D-HAPPO and each policy of the profile (`default` first, then e.g. the Fig. 5
    policies), from models/<method>/<policy>: what the budget check reads."""
    from lain.marl.train import METHODS
    models, seeds = Path(models_dir), params.experiments.seeds
    return {(m, pol): _curves(models / m / pol, seeds) for m in METHODS for pol in policies(params)}


def _panel_value(run_params: Params, panel: str) -> str:
    v = getattr(run_params.training, PANEL_KEY[panel])
    return v if isinstance(v, str) else f"{v:g}"


def fig4_groups(params: Params, models_dir: str | Path = MODELS) -> dict:
    """{panel: {label: curves over seeds}}, labels being the varied value (e.g. "relu")."""
    curves, panels = curve_groups(params, models_dir)
    return {panel: {label: curves[run] for run, label in members.items()}
            for panel, members in panels.items()}


def setting_value(params: Params, sweep: str, setting: str) -> float:
    for v in params.sweeps[sweep].values:
        if setting_name(params, sweep, v) == setting:
            return float(v)
    raise ConfigError(f"setting: {setting!r} is not a value of sweep {sweep!r} in this profile")


def evaluate_point(params: Params, sweep: str, setting: str, models_dir: str | Path = MODELS,
                   require_checkpoints: bool = True, with_references: bool = True):
    """One point of a sweep: every method Figs. 5-7 draw (lain.methods.figure_methods), tidy.

    Learned methods are evaluated once per training seed's checkpoint, on the same evaluation
    episodes as the baselines; their rows carry `train_seed`. The upper bound ("bound") is
    computed on the coordinated greedy's episodes. with_references=False: baselines and
    learned methods only.
    """
    import numpy as np
    import pandas as pd

    from lain.bounds import evaluate_with_bound
    from lain.evaluate import evaluate
    from lain.methods import figure_methods, get

    ev = params.evaluation
    value = setting_value(params, sweep, setting)
    p = params.sweep_setting(sweep, value)
    tag = dict(sweep=sweep, x=value, setting=setting)
    frames = []
    policy = policy_of(params, setting)
    for name in figure_methods():
        kind = get(name).kind
        if kind == "learned":
            for seed in params.experiments.seeds:
                ckpt = Path(models_dir) / name / policy / str(seed) / "checkpoint.pt"
                if not ckpt.exists():
                    if require_checkpoints:
                        raise FileNotFoundError(f"evaluate: no checkpoint {ckpt}")
                    continue
                frames.append(evaluate(name, p, ev.episodes, ev.seed, checkpoint=ckpt)
                              .assign(train_seed=seed, **tag))
        elif kind == "baseline" or with_references:
            if name == "bound":
                continue                                   # comes with coord-greedy below
            if name == "coord-greedy" and "bound" in figure_methods():
                df = evaluate_with_bound(name, p, ev.episodes, ev.seed)
                bound = df[["env", "episode"]].assign(
                    method="bound", completion_ratio=df["bound_completion_ratio"],
                    energy_efficiency_bit_per_j=np.nan, avg_latency_s=np.nan)
                frames += [df.assign(**tag), bound.assign(**tag)]
            else:
                frames.append(evaluate(name, p, ev.episodes, ev.seed).assign(**tag))
    return pd.concat(frames, ignore_index=True)


FIG4_RESULTS = "fig4.csv"


def evaluate_fig4(params: Params, models_dir: str | Path = MODELS,
                  require_checkpoints: bool = True):
    """Fig. 4's runs on the default setting's test episodes (evaluation.seed, .episodes), from
    each run's final checkpoint: its default D-HAPPO (method "default") and every variant of
    the profile (method = the variant's name), one block of rows per training seed
    (`train_seed`).
    What Fig. 4's claims are judged on: the validation episodes chose the training settings."""
    import pandas as pd

    from lain.evaluate import evaluate

    ev = params.evaluation
    models = Path(models_dir)
    runs = {v: models / "fig4" / v for v in fig4_runs(params)}
    frames = []
    for name, folder in runs.items():
        for seed in params.experiments.seeds:
            ckpt = folder / str(seed) / "checkpoint.pt"
            if not ckpt.exists():
                if require_checkpoints:
                    raise FileNotFoundError(f"evaluate_fig4: no checkpoint {ckpt}")
                continue
            frames.append(evaluate("dhappo", params, ev.episodes, ev.seed, checkpoint=ckpt)
                          .assign(method=name, train_seed=seed, setting="default"))
    if not frames:
        return pd.DataFrame(columns=["method", "train_seed", "env", "episode", "episode_reward",
                                     "completion_ratio"])
    return pd.concat(frames, ignore_index=True)


DERIVED = ("happo-derived", "dhappo-derived")   # lain.methods: the learners on derived features
DERIVED_RESULTS = "derived.csv"


def evaluate_derived(params: Params, models_dir: str | Path = MODELS,
                     require_checkpoints: bool = True):
    """The learners trained on the derived features (models/<method>-derived/default/<seed>,
    trained as the default policy is) on the default setting's test episodes, the episodes
    every method of Figs. 5-7 plays there: what the learners table compares them on."""
    import pandas as pd

    from lain.evaluate import evaluate
    ev = params.evaluation
    frames = []
    for name in DERIVED:
        for seed in params.experiments.seeds:
            ckpt = Path(models_dir) / name / "default" / str(seed) / "checkpoint.pt"
            if not ckpt.exists():
                if require_checkpoints:
                    raise FileNotFoundError(f"evaluate_derived: no checkpoint {ckpt}")
                continue
            frames.append(evaluate(name, params, ev.episodes, ev.seed, checkpoint=ckpt)
                          .assign(train_seed=seed, setting="default"))
    if not frames:
        return pd.DataFrame(columns=["method", "train_seed", "env", "episode",
                                     "completion_ratio"])
    return pd.concat(frames, ignore_index=True)


def derived_results(results_dir: str | Path = "results"):
    """results/derived.csv (the evaluate_derived stage), or None where it is absent."""
    import pandas as pd
    f = Path(results_dir) / DERIVED_RESULTS
    return pd.read_csv(f) if f.exists() else None


def fig4_results(results_dir: str | Path = "results"):
    """results/fig4.csv (the evaluate_fig4 stage), or None where it is absent."""
    import pandas as pd
    f = Path(results_dir) / FIG4_RESULTS
    return pd.read_csv(f) if f.exists() else None


def sweep_results(params: Params, sweep: str, results_dir: str | Path = "results"):
    """The evaluate stages' results of one sweep (results/<sweep>/<setting>.csv, for this
    profile's values only); where none exist (a notebook run outside the pipeline), the
    heuristics' results computed now, so that the figure still draws."""
    import pandas as pd

    from lain.evaluate import evaluate_sweep
    files = [Path(results_dir) / sweep / f"{setting_name(params, sweep, v)}.csv"
             for v in params.sweeps[sweep].values]
    found = [f for f in files if f.exists()]
    if found:
        return pd.concat([pd.read_csv(f) for f in found], ignore_index=True)
    print(f"no results in {Path(results_dir) / sweep}: drawing the heuristics only "
          "(run `dvc repro` for all methods)")
    return evaluate_sweep(params, sweep, ["gm-sp", "mu-so", "lb-rbo"], progress=False)


# --- the README's greedy comparison ------------------------------------------------------------
def compare_greedy(params=None, episodes: int = 8, seed: int = 1000, pull: str = "fifo",
                   methods=("coord-greedy", "naive-earliest-finish", "vcg+lb-rbo", "lb-rbo",
                            "all-local", "random")):
    """Mean completion of coord-greedy, naive earliest-finish (vcg assigner) and other methods
    of lain.baselines on the same episodes, each beside the mean bound of its own episodes."""
    import pandas as pd

    from lain.baselines import naive_earliest_finish
    from lain.bounds import episode_bounds
    from lain.env import BatchedEnv, run
    from lain.methods import make_method
    params = params or load_params()
    rows = []
    for name in methods:
        assigner, off = (("vcg", naive_earliest_finish) if name == "naive-earliest-finish"
                         else make_method(name, params, seed))
        env = BatchedEnv(params.scenario, n_envs=episodes, seed=seed, assigner=assigner,
                         ledger=True)
        run(env, off)
        b = episode_bounds(env, pull)
        rows.append({"method": name, "completion_ratio": b.completion_ratio.mean(),
                     "completion_sd": b.completion_ratio.std(),
                     "bound_completion_ratio": b.bound_completion_ratio.mean(),
                     "gap": b.gap.mean(), "episodes": episodes, "seed": seed})
    return pd.DataFrame(rows)
