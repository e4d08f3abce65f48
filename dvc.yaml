# Every figure is rebuilt by `dvc repro` from parameterised notebooks run by papermill.
# profile.yaml selects the profile of params.yaml (`make repro PROFILE=smoke` writes it).
# Executed notebooks and results are cached outs; figures are small outs kept in git.
# `--engine lain`: papermill's engine, the kernel stopped at once after the last cell
# (lain/papermill_engine.py).
# A stage's lain/ deps are the files its notebook (or `python -m lain.X`) runs: its imports
# followed through lain's own, those inside functions included. `python -m lain.deps` prints
# them per stage, to paste here; tests/test_deps.py fails when a list here differs. Other
# stages' outputs are listed as the files (or folders holding only outputs) a stage reads.
vars:
  - profile.yaml

stages:
  # Validates params.yaml first: a broken file stops here with the ConfigError message, before
  # any later stage removes its earlier outputs. Then checks profile.yaml against params.yaml:
  # after a sweep, seed or variant edit without `make repro` it rewrites profile.yaml and stops
  # (the stages below were expanded from the old lists), so that a second `dvc repro` builds the
  # edited grid. Then writes the resolved configuration split by reader (runs/resolved/...,
  # lain/resolve.py); each stage depends on the files it reads, so a change reruns only what it
  # touches. runs/resolved is cached so that `dvc pull` brings it with the models.
  params:
    cmd: python -m lain.resolve ${profile} runs/resolved --profile-file profile.yaml
    deps:
      - lain/__init__.py
      - lain/atomic.py
      - lain/config.py
      - lain/experiments.py
      - lain/resolve.py
      - lain/robustness.py
      - profile.yaml
    params:
      - params.yaml:
    outs:
      - runs/resolved

  table2:
    cmd: >-
      papermill notebooks/table2.ipynb runs/table2.ipynb -k python3 --engine lain --cwd .
      --log-level ERROR -p profile ${profile} -p out figures/table2.md
    deps:
      - runs/resolved/sections/scenario.json
      - runs/resolved/sections/training.json
      - notebooks/table2.ipynb
      - lain/__init__.py
      - lain/atomic.py
      - lain/config.py
      - lain/energy.py
      - lain/table2.py
    outs:
      - runs/table2.ipynb
      - figures/table2.md:
          cache: false

  explore:
    cmd: >-
      papermill notebooks/explore.ipynb runs/explore.ipynb -k python3 --engine lain --cwd .
      --log-level ERROR -p profile ${profile} -p out_dir figures
    deps:
      - runs/resolved/sections/scenario.json
      - runs/resolved/sections/baselines.json
      - runs/resolved/sections/evaluation.json
      - notebooks/explore.ipynb
      - lain/__init__.py
      - lain/assigners.py
      - lain/atomic.py
      - lain/auction.py
      - lain/baselines.py
      - lain/bounds.py
      - lain/calibrate.py
      - lain/channel.py
      - lain/config.py
      - lain/decision_kernels.py
      - lain/decisions.py
      - lain/deps.py
      - lain/energy.py
      - lain/env.py
      - lain/evaluate.py
      - lain/experiments.py
      - lain/marl/__init__.py
      - lain/marl/acting.py
      - lain/marl/actors.py
      - lain/marl/checkpoint.py
      - lain/marl/critic.py
      - lain/marl/happo.py
      - lain/marl/rollout.py
      - lain/marl/speed/__init__.py
      - lain/marl/speed/compiled_acting.py
      - lain/marl/speed/flat.py
      - lain/marl/speed/tanh.py
      - lain/marl/train.py
      - lain/method_info.py
      - lain/methods.py
      - lain/obs_rule.py
      - lain/outcomes.py
      - lain/plots.py
      - lain/stats.py
      - lain/theme.py
      - lain/world.py
    outs:
      - runs/explore.ipynb
      - figures/explore_map.pdf:
          cache: false
      - figures/explore_map.png:
          cache: false
      - figures/explore_backlog.pdf:
          cache: false
      - figures/explore_backlog.png:
          cache: false
      - figures/sanity.md:
          cache: false

  baselines:
    cmd: >-
      papermill notebooks/baselines.ipynb runs/baselines.ipynb -k python3 --engine lain --cwd .
      --log-level ERROR -p profile ${profile} -p out_dir figures -p results_dir results
    deps:
      - runs/resolved/sections/scenario.json
      - runs/resolved/sections/baselines.json
      - runs/resolved/sections/evaluation.json
      - runs/resolved/sweeps
      - notebooks/baselines.ipynb
      - lain/__init__.py
      - lain/assigners.py
      - lain/atomic.py
      - lain/auction.py
      - lain/baselines.py
      - lain/channel.py
      - lain/config.py
      - lain/decision_kernels.py
      - lain/decisions.py
      - lain/deps.py
      - lain/energy.py
      - lain/env.py
      - lain/evaluate.py
      - lain/experiments.py
      - lain/marl/__init__.py
      - lain/marl/acting.py
      - lain/marl/actors.py
      - lain/marl/checkpoint.py
      - lain/marl/critic.py
      - lain/marl/happo.py
      - lain/marl/rollout.py
      - lain/marl/speed/__init__.py
      - lain/marl/speed/compiled_acting.py
      - lain/marl/speed/flat.py
      - lain/marl/speed/tanh.py
      - lain/marl/train.py
      - lain/method_info.py
      - lain/methods.py
      - lain/obs_rule.py
      - lain/outcomes.py
      - lain/plots.py
      - lain/stats.py
      - lain/theme.py
      - lain/world.py
    outs:
      - runs/baselines.ipynb
      - results/baselines_fig5.csv:
          cache: false
      - results/baselines_fig6.csv:
          cache: false
      - results/baselines_fig7.csv:
          cache: false
      - figures/baselines_fig5.pdf:
          cache: false
      - figures/baselines_fig5.png:
          cache: false
      - figures/baselines_fig6.pdf:
          cache: false
      - figures/baselines_fig6.png:
          cache: false
      - figures/baselines_fig7.pdf:
          cache: false
      - figures/baselines_fig7.png:
          cache: false

  # --- learned methods: one run per method x trained setting x seed (lain/experiments.py) ---
  # A trained setting (a policy) is every setting, or with experiments.policy_per: uav_count
  # one per number of UAVs, trained over all settings of that count (policies/<setting>.json).
  # The models persist (dvc leaves them in place when it reruns a stage), so that an interrupted
  # stage resumes from its last checkpoint; `-p foreign restart` makes train() resume only an
  # interrupted run of the same run and training code, and start over from anything else.
  # Their code deps are also what the checkpoint's code fingerprint hashes
  # (lain.marl.train.TRAINING_CODE, from the same walk of the train notebook's imports).
  train:
    matrix:
      method: [happo, dhappo]
      setting: ${policies}
      seed: ${seeds}
    cmd: >-
      papermill notebooks/train.ipynb runs/train/${item.method}-${item.setting}-${item.seed}.ipynb
      -k python3 --engine lain --cwd . --log-level ERROR -p profile ${profile}
      -p method ${item.method} -p setting ${item.setting} -p seed ${item.seed} -p progress False
      -p foreign restart -p out_dir models/${item.method}/${item.setting}/${item.seed}
    deps:
      - runs/resolved/policies/${item.method}/${item.setting}.json
      - notebooks/train.ipynb
      - lain/__init__.py
      - lain/assigners.py
      - lain/atomic.py
      - lain/auction.py
      - lain/channel.py
      - lain/config.py
      - lain/decision_kernels.py
      - lain/decisions.py
      - lain/deps.py
      - lain/energy.py
      - lain/env.py
      - lain/experiments.py
      - lain/marl/__init__.py
      - lain/marl/acting.py
      - lain/marl/actors.py
      - lain/marl/checkpoint.py
      - lain/marl/critic.py
      - lain/marl/happo.py
      - lain/marl/rollout.py
      - lain/marl/speed/__init__.py
      - lain/marl/speed/compiled_acting.py
      - lain/marl/speed/flat.py
      - lain/marl/speed/tanh.py
      - lain/marl/train.py
      - lain/outcomes.py
      - lain/theme.py
      - lain/world.py
    outs:
      - runs/train/${item.method}-${item.setting}-${item.seed}.ipynb
      - models/${item.method}/${item.setting}/${item.seed}:
          persist: true

  # Fig. 4: D-HAPPO variants on the default setting, every seed of a variant in one stage
  # (experiments.parallel_runs at once: the runs are single-threaded and the machine has 2 cores).
  train_fig4:
    matrix:
      variant: ${fig4_variants}
    cmd: >-
      papermill notebooks/train.ipynb runs/train/fig4-${item.variant}.ipynb -k python3
      --engine lain --cwd . --log-level ERROR -p profile ${profile} -p method dhappo
      -p variant ${item.variant} -p every_seed True -p progress False -p foreign restart
      -p out_dir models/fig4/${item.variant}
    deps:
      - runs/resolved/variants/${item.variant}.json
      - notebooks/train.ipynb
      - lain/__init__.py
      - lain/assigners.py
      - lain/atomic.py
      - lain/auction.py
      - lain/channel.py
      - lain/config.py
      - lain/decision_kernels.py
      - lain/decisions.py
      - lain/deps.py
      - lain/energy.py
      - lain/env.py
      - lain/experiments.py
      - lain/marl/__init__.py
      - lain/marl/acting.py
      - lain/marl/actors.py
      - lain/marl/checkpoint.py
      - lain/marl/critic.py
      - lain/marl/happo.py
      - lain/marl/rollout.py
      - lain/marl/speed/__init__.py
      - lain/marl/speed/compiled_acting.py
      - lain/marl/speed/flat.py
      - lain/marl/speed/tanh.py
      - lain/marl/train.py
      - lain/outcomes.py
      - lain/theme.py
      - lain/world.py
    outs:
      - runs/train/fig4-${item.variant}.ipynb
      - models/fig4/${item.variant}:
          persist: true

  # The budget study: HAPPO and D-HAPPO, each with its shipped settings, on the default setting
  # alone (as Fig. 4's default run), one run per seed trained to the largest factor of
  # experiments.budget_study times training.total_env_steps, its checkpoint kept at every factor
  # (checkpoint_<update>.pt; runs/resolved/budget.json). One stage per run: the longest runs of
  # the pipeline (D-HAPPO's ~18 min of a core each), spread over the workers. D-HAPPO's 1x has
  # the Fig. 4 default run's weights (tests/test_budget.py) but is trained again here: the stages
  # then wait for no other and start with the first wave, at 1/8 of their cost (docs/budgets.md).
  train_budget:
    matrix:
      method: [happo, dhappo]
      seed: ${seeds}
    cmd: >-
      papermill notebooks/train.ipynb runs/train/budget-${item.method}-${item.seed}.ipynb
      -k python3 --engine lain --cwd . --log-level ERROR -p profile ${profile}
      -p method ${item.method} -p budget True -p seed ${item.seed} -p progress False
      -p foreign restart -p out_dir models/budget/${item.method}/${item.seed}
    deps:
      - runs/resolved/budget.json
      - notebooks/train.ipynb
      - lain/__init__.py
      - lain/assigners.py
      - lain/atomic.py
      - lain/auction.py
      - lain/channel.py
      - lain/config.py
      - lain/decision_kernels.py
      - lain/decisions.py
      - lain/deps.py
      - lain/energy.py
      - lain/env.py
      - lain/experiments.py
      - lain/marl/__init__.py
      - lain/marl/acting.py
      - lain/marl/actors.py
      - lain/marl/checkpoint.py
      - lain/marl/critic.py
      - lain/marl/happo.py
      - lain/marl/rollout.py
      - lain/marl/speed/__init__.py
      - lain/marl/speed/compiled_acting.py
      - lain/marl/speed/flat.py
      - lain/marl/speed/tanh.py
      - lain/marl/train.py
      - lain/outcomes.py
      - lain/theme.py
      - lain/world.py
    outs:
      - runs/train/budget-${item.method}-${item.seed}.ipynb
      - models/budget/${item.method}/${item.seed}:
          persist: true

  # The learners on the derived per-task features (training.observation: derived; model.md
  # §10), the default policy as the train stage trains it: a row of the learners table.
  train_derived:
    matrix:
      method: [happo, dhappo]
      seed: ${seeds}
    cmd: >-
      papermill notebooks/train.ipynb runs/train/${item.method}-derived-${item.seed}.ipynb
      -k python3 --engine lain --cwd . --log-level ERROR -p profile ${profile}
      -p method ${item.method} -p setting default -p derived True -p seed ${item.seed}
      -p progress False -p foreign restart
      -p out_dir models/${item.method}-derived/default/${item.seed}
    deps:
      - runs/resolved/derived.json
      - notebooks/train.ipynb
      - lain/__init__.py
      - lain/assigners.py
      - lain/atomic.py
      - lain/auction.py
      - lain/channel.py
      - lain/config.py
      - lain/decision_kernels.py
      - lain/decisions.py
      - lain/deps.py
      - lain/energy.py
      - lain/env.py
      - lain/experiments.py
      - lain/marl/__init__.py
      - lain/marl/acting.py
      - lain/marl/actors.py
      - lain/marl/checkpoint.py
      - lain/marl/critic.py
      - lain/marl/happo.py
      - lain/marl/rollout.py
      - lain/marl/speed/__init__.py
      - lain/marl/speed/compiled_acting.py
      - lain/marl/speed/flat.py
      - lain/marl/speed/tanh.py
      - lain/marl/train.py
      - lain/outcomes.py
      - lain/theme.py
      - lain/world.py
    outs:
      - runs/train/${item.method}-derived-${item.seed}.ipynb
      - models/${item.method}-derived/default/${item.seed}:
          persist: true

  # One point of a sweep: the five methods and the references on the evaluation episodes; the
  # learned methods play the checkpoints of the point's policy.
  evaluate:
    foreach: ${points}
    do:
      cmd: >-
        papermill notebooks/evaluate.ipynb runs/evaluate/${key}.ipynb -k python3 --engine lain
        --cwd . --log-level ERROR -p profile ${profile} -p sweep ${item.sweep}
        -p setting ${item.setting} -p require_checkpoints True
        -p out results/${item.sweep}/${item.setting}.csv
      deps:
        - runs/resolved/points/${key}.json
        - runs/resolved/settings/${item.setting}.json
        - runs/resolved/sections/baselines.json
        - runs/resolved/sections/evaluation.json
        - notebooks/evaluate.ipynb
        - lain/__init__.py
        - lain/assigners.py
        - lain/atomic.py
        - lain/auction.py
        - lain/baselines.py
        - lain/bounds.py
        - lain/channel.py
        - lain/config.py
        - lain/decision_kernels.py
        - lain/decisions.py
        - lain/deps.py
        - lain/energy.py
        - lain/env.py
        - lain/evaluate.py
        - lain/evaluate_runs.py
        - lain/experiments.py
        - lain/marl/__init__.py
        - lain/marl/acting.py
        - lain/marl/actors.py
        - lain/marl/checkpoint.py
        - lain/marl/critic.py
        - lain/marl/happo.py
        - lain/marl/rollout.py
        - lain/marl/speed/__init__.py
        - lain/marl/speed/compiled_acting.py
        - lain/marl/speed/flat.py
        - lain/marl/speed/tanh.py
        - lain/marl/train.py
        - lain/method_info.py
        - lain/methods.py
        - lain/obs_rule.py
        - lain/outcomes.py
        - lain/world.py
        - models/happo/${item.policy}
        - models/dhappo/${item.policy}
      outs:
        - runs/evaluate/${key}.ipynb
        - results/${item.sweep}/${item.setting}.csv:
            cache: false

  # Fig. 4's runs on the default setting's test episodes, each seed's final checkpoint: what
  # Fig. 4's orderings are judged on (the validation episodes chose the training settings).
  evaluate_fig4:
    cmd: >-
      papermill notebooks/evaluate_runs.ipynb runs/evaluate_fig4.ipynb -k python3 --engine lain
      --cwd . --log-level ERROR -p profile ${profile} -p runs fig4 -p require_checkpoints True
      -p out results/fig4.csv
    deps:
      - runs/resolved/settings/default.json
      - runs/resolved/sections/evaluation.json
      - runs/resolved/sections/experiments.json
      - notebooks/evaluate_runs.ipynb
      - lain/__init__.py
      - lain/assigners.py
      - lain/atomic.py
      - lain/auction.py
      - lain/baselines.py
      - lain/bounds.py
      - lain/channel.py
      - lain/config.py
      - lain/decision_kernels.py
      - lain/decisions.py
      - lain/deps.py
      - lain/energy.py
      - lain/env.py
      - lain/evaluate.py
      - lain/evaluate_runs.py
      - lain/experiments.py
      - lain/marl/__init__.py
      - lain/marl/acting.py
      - lain/marl/actors.py
      - lain/marl/checkpoint.py
      - lain/marl/critic.py
      - lain/marl/happo.py
      - lain/marl/rollout.py
      - lain/marl/speed/__init__.py
      - lain/marl/speed/compiled_acting.py
      - lain/marl/speed/flat.py
      - lain/marl/speed/tanh.py
      - lain/marl/train.py
      - lain/method_info.py
      - lain/methods.py
      - lain/obs_rule.py
      - lain/outcomes.py
      - lain/world.py
      - models/fig4
    outs:
      - runs/evaluate_fig4.ipynb
      - results/fig4.csv:
          cache: false

  # The budget study's kept checkpoints (every factor, every seed) on the default setting's test
  # episodes, beside obs-rule and the cap-blind rule: figures/budget and its claims rows.
  evaluate_budget:
    cmd: >-
      papermill notebooks/evaluate_runs.ipynb runs/evaluate_budget.ipynb -k python3 --engine lain
      --cwd . --log-level ERROR -p profile ${profile} -p runs budget -p require_checkpoints True
      -p out results/budget.csv
    deps:
      - runs/resolved/budget.json
      - runs/resolved/sections/baselines.json
      - runs/resolved/sections/evaluation.json
      - notebooks/evaluate_runs.ipynb
      - lain/__init__.py
      - lain/assigners.py
      - lain/atomic.py
      - lain/auction.py
      - lain/baselines.py
      - lain/bounds.py
      - lain/channel.py
      - lain/config.py
      - lain/decision_kernels.py
      - lain/decisions.py
      - lain/deps.py
      - lain/energy.py
      - lain/env.py
      - lain/evaluate.py
      - lain/evaluate_runs.py
      - lain/experiments.py
      - lain/marl/__init__.py
      - lain/marl/acting.py
      - lain/marl/actors.py
      - lain/marl/checkpoint.py
      - lain/marl/critic.py
      - lain/marl/happo.py
      - lain/marl/rollout.py
      - lain/marl/speed/__init__.py
      - lain/marl/speed/compiled_acting.py
      - lain/marl/speed/flat.py
      - lain/marl/speed/tanh.py
      - lain/marl/train.py
      - lain/method_info.py
      - lain/methods.py
      - lain/obs_rule.py
      - lain/outcomes.py
      - lain/world.py
      - models/budget
    outs:
      - runs/evaluate_budget.ipynb
      - results/budget.csv:
          cache: false

  # The learners on the derived per-task features at the default setting, on its test
  # episodes: rows of the learners table beside the default (paper-observation) learners.
  evaluate_derived:
    cmd: >-
      papermill notebooks/evaluate_runs.ipynb runs/evaluate_derived.ipynb -k python3 --engine lain
      --cwd . --log-level ERROR -p profile ${profile} -p runs derived -p require_checkpoints True
      -p out results/derived.csv
    deps:
      - runs/resolved/settings/default.json
      - runs/resolved/sections/evaluation.json
      - runs/resolved/sections/experiments.json
      - notebooks/evaluate_runs.ipynb
      - lain/__init__.py
      - lain/assigners.py
      - lain/atomic.py
      - lain/auction.py
      - lain/baselines.py
      - lain/bounds.py
      - lain/channel.py
      - lain/config.py
      - lain/decision_kernels.py
      - lain/decisions.py
      - lain/deps.py
      - lain/energy.py
      - lain/env.py
      - lain/evaluate.py
      - lain/evaluate_runs.py
      - lain/experiments.py
      - lain/marl/__init__.py
      - lain/marl/acting.py
      - lain/marl/actors.py
      - lain/marl/checkpoint.py
      - lain/marl/critic.py
      - lain/marl/happo.py
      - lain/marl/rollout.py
      - lain/marl/speed/__init__.py
      - lain/marl/speed/compiled_acting.py
      - lain/marl/speed/flat.py
      - lain/marl/speed/tanh.py
      - lain/marl/train.py
      - lain/method_info.py
      - lain/methods.py
      - lain/obs_rule.py
      - lain/outcomes.py
      - lain/world.py
      - models/happo-derived/default
      - models/dhappo-derived/default
    outs:
      - runs/evaluate_derived.ipynb
      - results/derived.csv:
          cache: false

  # D-HAPPO's robustness claim: the default policy's checkpoints and the rules on the test
  # episodes of the default setting under each shift of params.yaml `robustness.shifts`
  # (conditions no run trained on; runs/resolved/shifts.json), evaluation only.
  evaluate_shifted:
    cmd: >-
      papermill notebooks/claim_runs.ipynb runs/evaluate_shifted.ipynb -k python3 --engine lain
      --cwd . --log-level ERROR -p profile ${profile} -p runs shifted -p require_checkpoints True
      -p out results/shifted.csv
    deps:
      - runs/resolved/shifts.json
      - runs/resolved/sections/baselines.json
      - runs/resolved/sections/evaluation.json
      - runs/resolved/sections/experiments.json
      - notebooks/claim_runs.ipynb
      - lain/__init__.py
      - lain/assigners.py
      - lain/atomic.py
      - lain/auction.py
      - lain/baselines.py
      - lain/channel.py
      - lain/claim_runs.py
      - lain/config.py
      - lain/decision_kernels.py
      - lain/decisions.py
      - lain/deps.py
      - lain/energy.py
      - lain/env.py
      - lain/evaluate.py
      - lain/experiments.py
      - lain/marl/__init__.py
      - lain/marl/acting.py
      - lain/marl/actors.py
      - lain/marl/checkpoint.py
      - lain/marl/critic.py
      - lain/marl/happo.py
      - lain/marl/rollout.py
      - lain/marl/speed/__init__.py
      - lain/marl/speed/compiled_acting.py
      - lain/marl/speed/flat.py
      - lain/marl/speed/tanh.py
      - lain/marl/train.py
      - lain/method_info.py
      - lain/methods.py
      - lain/obs_rule.py
      - lain/outcomes.py
      - lain/robustness.py
      - lain/tools/__init__.py
      - lain/tools/latent.py
      - lain/world.py
      - models/happo/default
      - models/dhappo/default
    outs:
      - runs/evaluate_shifted.ipynb
      - results/shifted.csv:
          cache: false

  # D-HAPPO's decision-diversity claim: the default policy's checkpoints on the default
  # setting's test episodes, each decision's action entropy (D-HAPPO: the mixture over latents)
  # and the latent's mutual information with the action (lain.marl.latent).
  diversity:
    cmd: >-
      papermill notebooks/claim_runs.ipynb runs/diversity.ipynb -k python3 --engine lain
      --cwd . --log-level ERROR -p profile ${profile} -p runs diversity -p require_checkpoints True
      -p out results/diversity.csv
    deps:
      - runs/resolved/settings/default.json
      - runs/resolved/sections/diversity.json
      - runs/resolved/sections/evaluation.json
      - runs/resolved/sections/experiments.json
      - notebooks/claim_runs.ipynb
      - lain/__init__.py
      - lain/assigners.py
      - lain/atomic.py
      - lain/auction.py
      - lain/baselines.py
      - lain/channel.py
      - lain/claim_runs.py
      - lain/config.py
      - lain/decision_kernels.py
      - lain/decisions.py
      - lain/deps.py
      - lain/energy.py
      - lain/env.py
      - lain/evaluate.py
      - lain/experiments.py
      - lain/marl/__init__.py
      - lain/marl/acting.py
      - lain/marl/actors.py
      - lain/marl/checkpoint.py
      - lain/marl/critic.py
      - lain/marl/happo.py
      - lain/marl/rollout.py
      - lain/marl/speed/__init__.py
      - lain/marl/speed/compiled_acting.py
      - lain/marl/speed/flat.py
      - lain/marl/speed/tanh.py
      - lain/marl/train.py
      - lain/method_info.py
      - lain/methods.py
      - lain/obs_rule.py
      - lain/outcomes.py
      - lain/robustness.py
      - lain/tools/__init__.py
      - lain/tools/latent.py
      - lain/world.py
      - models/happo/default
      - models/dhappo/default
    outs:
      - runs/diversity.ipynb
      - results/diversity.csv:
          cache: false

  # Every training run's validation curve (models/**/curve.csv), without its checkpoint, to
  # results/curves, which git tracks with the evaluate stages' tables: what Fig. 4, the budget
  # figure and the report read, so that a fresh clone draws the published curves.
  curves:
    cmd: python -m lain.curves models results/curves
    deps:
      - lain/__init__.py
      - lain/atomic.py
      - lain/curves.py
      - models/happo
      - models/dhappo
      - models/happo-derived
      - models/dhappo-derived
      - models/fig4
      - models/budget
    outs:
      - results/curves:
          cache: false

  fig4:
    cmd: >-
      papermill notebooks/fig4.ipynb runs/fig4.ipynb -k python3 --engine lain --cwd .
      --log-level ERROR -p profile ${profile} -p results_dir results -p out_dir figures
    deps:
      - runs/resolved/sections/experiments.json
      - runs/resolved/sections/training.json
      - notebooks/fig4.ipynb
      - lain/__init__.py
      - lain/atomic.py
      - lain/config.py
      - lain/experiments.py
      - lain/method_info.py
      - lain/outcomes.py
      - lain/plots.py
      - lain/results.py
      - lain/stats.py
      - lain/theme.py
      - results/curves/fig4
    outs:
      - runs/fig4.ipynb
      - figures/fig4.pdf:
          cache: false
      - figures/fig4.png:
          cache: false

  budget:
    cmd: >-
      papermill notebooks/budget.ipynb runs/budget.ipynb -k python3 --engine lain --cwd .
      --log-level ERROR -p profile ${profile} -p results_dir results -p out_dir figures
    deps:
      - runs/resolved/budget.json
      - notebooks/budget.ipynb
      - lain/__init__.py
      - lain/atomic.py
      - lain/config.py
      - lain/experiments.py
      - lain/method_info.py
      - lain/outcomes.py
      - lain/plots.py
      - lain/results.py
      - lain/stats.py
      - lain/theme.py
      - results/budget.csv
      - results/curves/budget
    outs:
      - runs/budget.ipynb
      - figures/budget.pdf:
          cache: false
      - figures/budget.png:
          cache: false

  fig:
    foreach: [fig5, fig6, fig7]
    do:
      cmd: >-
        papermill notebooks/${item}.ipynb runs/${item}.ipynb -k python3 --engine lain --cwd .
        --log-level ERROR -p profile ${profile} -p results_dir results -p out_dir figures
      deps:
        - runs/resolved/sweeps/${item}.json
        - notebooks/${item}.ipynb
        - lain/__init__.py
        - lain/atomic.py
        - lain/config.py
        - lain/experiments.py
        - lain/method_info.py
        - lain/outcomes.py
        - lain/plots.py
        - lain/results.py
        - lain/stats.py
        - lain/theme.py
        - results/${item}
      outs:
        - runs/${item}.ipynb
        - figures/${item}.pdf:
            cache: false
        - figures/${item}.png:
            cache: false

  # The claims (figures/claims.md) and the README's results block (figures/results.md, copied
  # into README.md by `python -m lain.readme`, which `make repro` runs after dvc).
  report:
    cmd: >-
      papermill notebooks/report.ipynb runs/report.ipynb -k python3 --engine lain --cwd .
      --log-level ERROR -p profile ${profile} -p results_dir results -p out figures/claims.md
      -p block figures/results.md -p losses figures/losses
    deps:
      - runs/resolved/sweeps
      - runs/resolved/sections/experiments.json
      - runs/resolved/sections/evaluation.json
      - notebooks/report.ipynb
      - lain/__init__.py
      - lain/atomic.py
      - lain/claims.py
      - lain/config.py
      - lain/experiments.py
      - lain/machine.py
      - lain/method_info.py
      - lain/outcomes.py
      - lain/plots.py
      - lain/readme.py
      - lain/results.py
      - lain/runstatus.py
      - lain/stats.py
      - lain/tables.py
      - lain/theme.py
      - lain/verdicts.py
      - results/fig5
      - results/fig6
      - results/fig7
      - results/fig4.csv
      - results/derived.csv
      - results/shifted.csv
      - results/diversity.csv
      - results/budget.csv
      - results/curves
    outs:
      - runs/report.ipynb
      - figures/claims.md:
          cache: false
      - figures/results.md:
          cache: false
      - figures/losses.pdf:
          cache: false
      - figures/losses.png:
          cache: false
