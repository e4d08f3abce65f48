"""`python -m lain.resolve PROFILE OUT_DIR`: validate params.yaml and write what each stage reads.

The pipeline's first stage. A broken params.yaml stops here with the ConfigError message,
before any later stage removes its outputs. Otherwise OUT_DIR gets the resolved configuration
(profile applied) split by who reads it, and every later stage depends on its own files only:

    params.json              everything (a record for people; no stage depends on it)
    sections/<name>.json     one top-level section: scenario, training, baselines, evaluation,
                             experiments
    sweeps/<sweep>.json      one sweep's definition (its figure depends on it)
    settings/<setting>.json  scenario and training of one setting (its train stages)
    variants/<variant>.json  scenario, training and seeds of one Fig. 4 variant
    points/<point>.json      one sweep point: sweep, setting, x (its evaluate stage)

A file whose content does not change keeps its hash, so changing one sweep value reruns only
the new point's train and evaluate stages, the stages that read that sweep, and the report.
"""
from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

from lain.config import ConfigError, Params, load_params
from lain.experiments import points, setting_params, settings, variant_params

SECTIONS = ("scenario", "training", "baselines", "evaluation", "experiments")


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
    seeds = list(params.experiments.seeds)
    for variant in params.experiments.fig4_variants:
        p = variant_params(params, variant).model_dump(mode="json")
        files[f"variants/{variant}.json"] = _dump(
            {"scenario": p["scenario"], "training": p["training"], "seeds": seeds})
    files.update({f"points/{name}.json": _dump(point) for name, point in points(params).items()})
    return files


def write_resolved(profile: str, out_dir: str | Path, params_path: str | Path = "params.yaml"
                   ) -> dict[str, str]:
    """Validate, then replace out_dir as a whole (nothing half-written is left behind)."""
    files = resolved_files(load_params(params_path, profile=profile))
    out = Path(out_dir)
    tmp = out.with_name(out.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    for rel, text in files.items():
        (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp / rel).write_text(text)
    shutil.rmtree(out, ignore_errors=True)
    tmp.rename(out)
    return files


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2:
        print("usage: python -m lain.resolve PROFILE OUT_DIR", file=sys.stderr)
        return 2
    try:
        write_resolved(args[0], args[1])
    except ConfigError as exc:
        print(f"ConfigError: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
