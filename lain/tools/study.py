"""Training settings compared on the validation episodes: `python -m lain.tools.study A.json B.json ...`.

Each file is the `--json` output of one `python -m lain.bench learn` run (one setting, the same
seeds, the same validation episodes). Per setting: the validation completion at a few env-step
marks and at the plateau (the mean over the last fifth of the validations), as the mean over the
training seeds with its 95% t-interval, and each one's difference from the first file's setting,
paired by seed (the same seed's run under both settings, read on the same episodes). Also the
env-steps to the plateau and the critic's explained variance over the last fifth of the updates,
and for D-HAPPO the final policy's completion at z_K = 0 and with its latents drawn.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from lain.stats import mean_ci

__all__ = ["completion_at", "compare", "main"]

MARKS = (10_500, 15_000, 21_000, 31_500)


def completion_at(curve: dict, mark: int) -> float:
    """The last validation completion at or before `mark` env-steps (NaN if the run is shorter,
    or has no validation by then)."""
    steps = np.asarray(curve["env_steps"], float)
    comp = np.asarray(curve["val_completion_ratio"], float)
    ok = (steps <= mark) & np.isfinite(comp)
    if steps[-1] < mark or not ok.any():
        return float("nan")
    return float(comp[np.flatnonzero(ok)[-1]])


def _per_seed(result: dict, method: str, marks: tuple[int, ...]) -> dict[int, dict]:
    out = {}
    for row in result["rows"]:
        if row["method"] != method:
            continue
        curve = result["curves"][f"{method}/{row['seed']}"]
        out[row["seed"]] = {**{m: completion_at(curve, m) for m in marks},
                            "plateau": row["plateau_completion"],
                            # the final policy at z_K = 0 and with its latents drawn (D-HAPPO)
                            "final": row.get("final_completion", float("nan")),
                            "sampled": row.get("final_sampled_completion", float("nan")),
                            "steps_to_plateau": row["steps_to_plateau"],
                            "value_ev": row.get("value_ev", float("nan"))}
    return out


def compare(results: dict[str, dict], method: str = "happo",
            marks: tuple[int, ...] = MARKS) -> list[dict]:
    """One row per setting (the keys of `results`, the first the baseline): per mark and the
    plateau the (mean, half-width) over seeds, and the paired difference from the baseline
    over the seeds both have."""
    names = list(results)
    runs = {n: _per_seed(results[n], method, marks) for n in names}
    base = runs[names[0]]
    cols = (*marks, "plateau", "final", "sampled")
    rows = []
    for n in names:
        mine = runs[n]
        row = {"setting": n, "seeds": sorted(mine),
               "obs_rule": results[n]["references"]["obs-rule"]}
        for c in cols:
            row[c] = mean_ci([r[c] for r in mine.values()])
            shared = [s for s in mine if s in base]
            row[f"{c}_diff"] = mean_ci([mine[s][c] - base[s][c] for s in shared])
        for c in ("steps_to_plateau", "value_ev"):
            row[c] = float(np.nanmedian([r[c] for r in mine.values()])) if mine else float("nan")
        rows.append(row)
    return rows


def _pts(iv: tuple[float, float], signed: bool = False) -> str:
    mu, hw = iv
    if not np.isfinite(mu):
        return "-"
    return f"{100 * mu:+.1f} ± {100 * hw:.1f}" if signed else f"{100 * mu:.1f} ± {100 * hw:.1f}"


def table(rows: list[dict], marks: tuple[int, ...] = MARKS) -> str:
    """Markdown: completion (%) per mark and plateau, and below each the paired difference
    from the first setting (points); where some run has them (D-HAPPO), the final policy with
    the latent's mode z_K = 0 and with its latents drawn."""
    cols = (*marks, "plateau")
    head = ["setting", *(f"at {m:,}" for m in marks), "plateau"]
    if any(np.isfinite(r["sampled"][0]) for r in rows):
        cols += ("final", "sampled")
        head += ["final, z = 0", "final, latent drawn"]
    head += ["to plateau", "value EV"]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for i, r in enumerate(rows):
        cells = [_pts(r[c]) + ("" if i == 0 else f" ({_pts(r[f'{c}_diff'], True)})")
                 for c in cols]
        out.append(f"| {r['setting']} | " + " | ".join(cells)
                   + f" | {r['steps_to_plateau']:,.0f} | {r['value_ev']:.2f} |")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lain.tools.study", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("files", nargs="+", type=Path,
                    help="`python -m lain.bench learn --json` outputs; the first is the baseline")
    ap.add_argument("--method", default="happo", choices=["happo", "dhappo"])
    ap.add_argument("--marks", type=int, nargs="+", default=list(MARKS),
                    help="env-steps at which to read the validation curves")
    args = ap.parse_args(argv)
    results = {}
    for f in args.files:
        try:
            results[f.stem] = json.loads(f.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            ap.error(f"{f}: not a `python -m lain.bench learn --json` output ({exc})")
    rows = compare(results, args.method, tuple(args.marks))
    print("obs-rule on these validation episodes: "
          + ", ".join(f"{r['setting']} {100 * r['obs_rule']:.1f}" for r in rows))
    print(table(rows, tuple(args.marks)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
