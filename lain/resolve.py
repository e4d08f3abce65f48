"""`python -m lain.resolve PROFILE OUT_DIR`: validate params.yaml and write what each stage reads.

The pipeline's first stage. A broken params.yaml stops here with the ConfigError message,
before any later stage removes its outputs. Otherwise OUT_DIR gets the resolved configuration
(profile applied) split by who reads it, and every later stage depends on its own files only:

    params.json              everything (a record for people; no stage depends on it)
    sections/<name>.json     one top-level section: scenario, training, baselines, evaluation,
                             experiments, diversity
    sweeps/<sweep>.json      one sweep's definition (its figure depends on it)
    settings/<setting>.json  scenario and training of one setting (its evaluate stages)
    policies/<policy>.json   what one policy's train stages read: the validation scenario,
                             training, and the settings and scenarios it is trained over
    variants/<run>.json      the same for one Fig. 4 run (its default D-HAPPO or a variant:
                             the default setting alone), with seeds
    budget.json              the budget study's runs: each learner's training, its kept updates
    derived.json             the same for the runs on the derived features (train_derived)
    points/<point>.json      one sweep point: sweep, setting, x, policy (its evaluate stage)
    shifts.json              each robustness shift and the default scenario under it
                             (evaluate_shifted); a shift that is a trained scenario stops here

A file whose content does not change keeps its hash, so changing one sweep value reruns only
the new point's train and evaluate stages, the stages that read that sweep, and the report.

With `--profile-file profile.yaml` (as dvc.yaml calls it) it first checks that file, the lists
dvc.yaml's matrix and foreach stages were expanded from, against what `python -m lain.experiments
PROFILE` writes for params.yaml now. If the grid differs (a sweep value, seed or Fig. 4 variant
was added or removed without `make repro`), it rewrites the file the way lain.experiments does,
says what changed and exits with status 3 before writing OUT_DIR: the stages dvc expanded are the
old grid's, so nothing after this stage may run. A second `dvc repro` expands the new grid.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import yaml

from lain.atomic import replace_dir
from lain.config import ConfigError, Params, load_params
from lain.experiments import (BUDGET_METHODS, LEARNERS, budget_keep, budget_params,
                              derived_params, fig4_runs, points, policies, policy_params,
                              policy_settings, profile_content, setting_params, settings,
                              training_scenarios, variant_params, write_profile)
from lain.robustness import shift_names, shifted_params

SECTIONS = ("scenario", "training", "baselines", "evaluation", "experiments", "diversity")


def _dump(obj) -> str:
    return json.dumps(obj, indent=1, sort_keys=True) + "\n"


def resolved_files(params: Params) -> dict[str, str]:
    """{relative path: JSON text} of everything the stages depend on."""
    every = params.model_dump(mode="json", exclude={"profiles"})
    files = {"params.json": _dump(every)}
    files.update({f"sections/{s}.json": _dump(every[s]) for s in SECTIONS})
    files.update({f"sweeps/{s}.json": _dump(v) for s, v in every["sweeps"].items()})
    for setting in settings(params):
        p = setting_params(params, setting).model_dump(mode="json")
        files[f"settings/{setting}.json"] = _dump({k: p[k] for k in ("scenario", "training")})
    for method in LEARNERS:                   # what each learner's train stages of a policy read
        for policy in policies(params):
            files[f"policies/{method}/{policy}.json"] = _dump(
                _policy_record(params, policy, policy_params(params, policy, method)))
    seeds = list(params.experiments.seeds)
    for run in fig4_runs(params):             # D-HAPPO on the default setting alone
        p = variant_params(params, run).model_dump(mode="json")
        files[f"variants/{run}.json"] = _dump(
            {"scenario": p["scenario"], "training": p["training"], "settings": ["default"],
             "training_scenarios": [p["scenario"]], "seeds": seeds})
    # the budget study (train_budget, evaluate_budget): each learner's run and its kept updates
    files["budget.json"] = _dump(
        {m: {"training": budget_params(params, m).model_dump(mode="json")["training"],
             "keep": {str(u): s for u, s in budget_keep(params, m).items()}}
         for m in BUDGET_METHODS} | {"scenario": params.model_dump(mode="json")["scenario"],
                                     "seeds": seeds})
    files["derived.json"] = _dump(
        {m: _policy_record(params, "default", derived_params(params, m)) for m in LEARNERS}
        | {"seeds": seeds})
    files.update({f"points/{name}.json": _dump(point) for name, point in points(params).items()})
    files["shifts.json"] = _dump(_shift_records(params))
    return files


def _shift_records(params: Params) -> dict:
    """What evaluate_shifted reads: each shift and the default scenario under it."""
    return {name: {"shift": params.robustness.shifts[name].model_dump(mode="json"),
                   "scenario": shifted_params(params, name).scenario.model_dump(mode="json")}
            for name in shift_names(params)}


def _policy_record(params: Params, policy: str, run_params: Params) -> dict:
    """What a train stage of `policy` reads; run_params: that run's (validation scenario and
    training), `params` the profile's, which say what the policy is trained over."""
    p = run_params.model_dump(mode="json")
    return {"scenario": p["scenario"], "training": p["training"],
            "settings": policy_settings(params, policy),
            "training_scenarios": [sc.model_dump(mode="json")
                                   for sc in training_scenarios(params, policy)]}


def write_resolved(profile: str, out_dir: str | Path, params_path: str | Path = "params.yaml"
                   ) -> dict[str, str]:
    """Validate, then replace out_dir as a whole (nothing half-written is left behind)."""
    files = resolved_files(load_params(params_path, profile=profile))
    Path(out_dir).parent.mkdir(parents=True, exist_ok=True)
    replace_dir(out_dir, files)
    return files


# What profile.yaml holds, by key: how each is named in the message.
GRID = {"profile": "profile", "settings": "settings", "policies": "trained settings",
        "seeds": "seeds",
        "fig4_variants": "Fig. 4 variants", "points": "sweep points"}
STALE_PROFILE = 3                    # the exit status when profile.yaml had to be rewritten


def _grid_changes(old: dict, new: dict) -> list[str]:
    """What differs between two profile.yaml contents, e.g. ["settings added: fig7_14000000"]."""
    out = []
    for key, label in GRID.items():
        a, b = old.get(key), new.get(key)
        if a == b:
            continue
        if key == "profile" or not isinstance(a, (list, dict)) or not isinstance(b, (list, dict)):
            out.append(f"{label}: {a!r} -> {b!r}")
            continue
        added = [str(x) for x in b if x not in a]
        removed = [str(x) for x in a if x not in b]
        out += [f"{label} {verb}: {', '.join(xs)}" for verb, xs in
                (("added", added), ("removed", removed)) if xs]
        if not added and not removed:              # same members: order or content changed
            out.append(f"{label} changed: {a!r} -> {b!r}")
    return out


def sync_profile(profile: str, profile_file: str | Path = "profile.yaml",
                 params_path: str | Path = "params.yaml") -> list[str]:
    """Compare profile_file with what `python -m lain.experiments PROFILE` makes of params_path;
    where the grid differs, rewrite the file as that command does. Returns what changed ([]: the
    same grid, and the file is left as it is)."""
    path = Path(profile_file)
    new = profile_content(profile, params_path)
    try:
        old = yaml.safe_load(path.read_text()) if path.exists() else None
    except yaml.YAMLError:
        old = None
    changes = (_grid_changes(old, new) if isinstance(old, dict)
               else [f"{path} was missing or unreadable"])
    if changes:
        write_profile(profile, params_path, path)
    return changes


def main(argv: list[str] | None = None) -> int:
    import argparse
    ap = argparse.ArgumentParser(prog="python -m lain.resolve")
    ap.add_argument("profile")
    ap.add_argument("out_dir")
    ap.add_argument("--profile-file", default=None,
                    help="check this profile.yaml against params.yaml first (dvc.yaml does)")
    args = ap.parse_args(argv)
    try:
        if args.profile_file is not None:
            changes = sync_profile(args.profile, args.profile_file)
            if changes:
                print(f"{args.profile_file} did not match params.yaml (profile "
                      f"{args.profile!r}): " + "; ".join(changes) + f".\n{args.profile_file} "
                      "has been updated; run `dvc repro` again (or `make repro`; after `dvc exp "
                      "run`, run that again). The pipeline stops here: the stages dvc expanded "
                      "this time are the old grid's.", file=sys.stderr)
                return STALE_PROFILE
        write_resolved(args.profile, args.out_dir)
    except ConfigError as exc:
        print(f"ConfigError: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
