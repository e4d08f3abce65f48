# Every figure is rebuilt by `dvc repro` from parameterised notebooks run by papermill.
# profile.yaml selects the profile of params.yaml (`make repro PROFILE=smoke` writes it).
# Executed notebooks and results are cached outs; figures are small outs kept in git.
vars:
  - profile.yaml

stages:
  # Validates params.yaml first: a broken file stops here with the ConfigError message, before
  # any later stage removes its earlier outputs. Every stage depends on the resolved params.
  params:
    cmd: python -m lain.config --profile ${profile} --out runs/params.json
    deps:
      - lain/config.py
    params:
      - params.yaml:
    outs:
      - runs/params.json:
          cache: false

  table2:
    cmd: >-
      papermill notebooks/table2.ipynb runs/table2.ipynb -k python3 --cwd . --log-level ERROR
      -p profile ${profile} -p out figures/table2.md
    deps:
      - runs/params.json
      - notebooks/table2.ipynb
      - lain/report.py
      - lain/config.py
    params:
      - scenario
      - training
      - profiles
    outs:
      - runs/table2.ipynb
      - figures/table2.md:
          cache: false

  explore:
    cmd: >-
      papermill notebooks/explore.ipynb runs/explore.ipynb -k python3 --cwd . --log-level ERROR
      -p profile ${profile} -p out_dir figures
    deps:
      - runs/params.json
      - notebooks/explore.ipynb
      - lain
    params:
      - scenario
      - baselines
      - evaluation
      - profiles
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
      papermill notebooks/baselines.ipynb runs/baselines.ipynb -k python3 --cwd .
      --log-level ERROR -p profile ${profile} -p out_dir figures -p results_dir results
    deps:
      - runs/params.json
      - notebooks/baselines.ipynb
      - lain
    params:
      - scenario
      - baselines
      - evaluation
      - sweeps
      - profiles
    outs:
      - runs/baselines.ipynb
      - results/baselines_fig5.csv
      - results/baselines_fig6.csv
      - results/baselines_fig7.csv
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
