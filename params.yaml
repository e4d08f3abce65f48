# Every number of the project. Read only through lain.config.load_params (pydantic, validated).
# "Table II" = the paper's Table II; "model.md §N" = section N of docs/model.md (the modelling
# decisions and their reasons); "free" = a parameter the paper leaves open, calibrated on the
# heuristic baselines only (`python -m lain.calibrate`; docs/calibration.md).

scenario:
  region_m: 1000.0            # model.md §1: 1000 m x 1000 m
  uav_altitude_m: 30.0        # Table II: H
  n_uavs: 6                   # Sec. V: six UAVs (Fig. 5 sweeps 2..10)
  slots: 100                  # Sec. V: T = 100
  slot_s: 1.0                 # free (tau): 1 s keeps latency in the paper's 1.5-2.3 s range
  epoch_slots: 25             # model.md §1: auction every 25 slots
  k_pull: 30                  # free: tasks a UAV takes from its area per slot; large enough that
                              # compute and bandwidth bind, not dispatch (model.md §11 prototype notes)
  uav_range_m: 300.0          # free: UAV-to-UAV offloading range (single hop)
  assigner: vcg               # vcg | paper-greedy | nearest | gm-sp | mu-so | lb-rbo
  # Task areas (Eq. 1): centres spread so that distances to the TBSs and the ABS differ.
  # backlog = N_m tasks at t = 0 (free); arrival_rate = lambda_m Poisson arrivals per slot (free:
  # 24 (4 x 24 x 0.225 Gcycles = 21.6 GHz offered against 22 GHz of CPUs) is the lowest load tried
  # (20, 22, 24, 26, 27) at which every calibration target holds: the coordinated greedy >= 7 and
  # the upper bound >= 10 points above the best state-blind mixture, the best baseline 60-90%;
  # at 18 the greedy led the mixture by ~3 points only (docs/calibration.md)
  areas:
    - {x: 220.0, y: 260.0, radius: 100.0, backlog: 20, arrival_rate: 24.0}
    - {x: 820.0, y: 200.0, radius: 100.0, backlog: 20, arrival_rate: 24.0}
    - {x: 700.0, y: 800.0, radius: 100.0, backlog: 20, arrival_rate: 24.0}
    - {x: 200.0, y: 760.0, radius: 100.0, backlog: 20, arrival_rate: 24.0}
  # Two ground stations (model.md §1: antenna height 25 m); positions free.
  tbs:
    - {x: 300.0, y: 300.0, height: 25.0}
    - {x: 650.0, y: 750.0, height: 25.0}
  abs: {x: 500.0, y: 500.0, altitude: 300.0}   # model.md §1: over the region centre, 300 m (free)
  task:
    size_mean_mbit: 0.75      # Table II: d ~ U[0.5, 1.0] Mbit (Fig. 6 sweeps the mean 0.3..1.1)
    size_rel_halfwidth: 0.3333333333333333   # U[mean (1 - h), mean (1 + h)]: h = 1/3 gives [0.5, 1.0]
    cycles_per_bit: 300.0     # Table II
    deadline_slots_min: 1     # free: relative deadline, integer slots, uniform in [min, max]
    deadline_slots_max: 4
    burst_ratio: 1.0          # free: bursty arrivals (the paper's "dynamic task arrivals"): each area is
                              # busy (rate lambda r) or calm (lambda (2 - r)) in turn; 1 = plain Poisson
    burst_switch: 0.1         # free: probability per slot that an area switches busy <-> calm (model.md §2)
  cpu:
    uav_hz: 2.0e9             # Table II: f_u
    tbs_hz: 3.0e9             # Table II: f_b
    abs_hz: 4.0e9             # Table II: f_h
    kappa_uav: 1.0e-28        # Table II: kappa_u
    kappa_tbs: 1.0e-28        # paper silent: same switched-capacitance coefficient as the UAV
    kappa_abs: 1.0e-28        # paper silent: same as above
  channel:
    carrier_hz: 2.4e9         # Table II: f_c
    bandwidth_hz: 1.0e7       # Table II: B = 10 MHz per receiving node (Fig. 7 sweeps 2..18 MHz)
    noise_dbm: -114.0         # Table II: N_G, a fixed power as the paper gives it (not N_0 B): a wider
                              # band raises the rate linearly, which flatters wide bands in Fig. 7
    tx_power_w: 0.5           # free: P_u, literature range 0.1..1 W (model.md §4)
    g0_db: -50.0              # model.md §4: G0 = -50 dB at 1 m
    los_a: 9.61               # model.md §4: urban Al-Hourani constants
    los_b: 0.16
    zeta_los_db: 1.0
    zeta_nlos_db: 20.0
  flight:
    mass_kg: 2.0              # model.md §5: gives p_hov = 35.0 W (Table II's P_fly)
    gravity: 9.81
    propeller_radius_m: 0.2
    n_propellers: 4
    air_density: 1.225
    v_max: 15.0               # Table II
    p_max_w: 60.0             # Table II
    p_stop_w: 10.0            # Table II
  reward:
    alpha: 1.0                # Eq. 38: weight of processing + offloading energy (per J); paper silent
    gamma: 1.0                # Eq. 38: reward per task that will succeed; paper silent
  assignment:                 # large timescale (Sec. IV-A/B, Alg. 1-2, model.md §8), run inside the env
    gamma1: 0.001             # paper silent: weight of estimated energy E~ (J); a cost: U = g2 S~ - g1 E~
    gamma2: 1.0               # paper silent: weight of estimated successful tasks S~
    beta: 1.0                 # Eq. 33 bid scale; any beta > 0 gives the same assignment
    capacity: null            # UAV places per area; null = n_uavs (no hard cap, marginal values decide)
    horizon_epochs: 3         # paper silent: the estimate counts stay and arrivals up to this many epochs
                              # from the start of the auction's own (1 = up to the next auction); areas
                              # are up to ~50 s of flight apart, longer than an epoch: with 1 a far empty
                              # area earned nothing, with 2 one area stayed empty in one validation
                              # episode, with 3 (and 4) none (model.md §8; docs/calibration.md)
    mu_so_w_proximity: 0.5    # MU-SO: score = w_p proximity + w_u urgency (both scaled to [0, 1]);
    mu_so_w_urgency: 0.5      #   equal weights, the paper gives none

baselines:                    # set once from the paper's wording (Sec. V), never tuned on learners
  mu_so:                      # static rule: tasks above the scenario's mean size (the paper's
                              # relative "computation-intensive"; it follows Fig. 6's size sweep)
    tbs_distance_m: 300.0     # are offloaded to the nearest TBS if it is this close, else the ABS
  random_mix:                 # sanity yardstick, not a method: local with probability p, else uniform
                              # over the allowed remote destinations; p = the candidate with the best
                              # completion on the validation episodes of the same setting
    p_local: [0.0, 0.15, 0.3, 0.45, 0.6, 0.75, 0.9]
  obs_rule:                   # yardstick, not a method (lain/obs_rule.py, model.md §11): per task the allowed
                              # destination with the best linear score over the derived per-task features
                              # (DEST_FEATURES); weights = the candidate with the best mean completion on the
                              # validation episodes of the same setting, never the test episodes. The whole
                              # search (103 candidates, 5 batches) takes ~17 s at the default setting (16
                              # episodes, compiled; 48 s in numpy), run once per evaluate stage
    random_candidates: 20     # random unit directions scored in one batch beside the 3 hand rules: at the
                              # default setting the best start was one of them (0.888 vs 0.883, validation)
    rounds: 4                 # coordinate refinement around the best, 20 candidates a round (every weight but
                              # `usable`'s, +-step): at the default setting rounds 1-2 gained 0.1 point, 3-4 none
    step: 0.5                 # first step on unit-norm weights, large enough to change choices; halved after a
                              # round that improves nothing
    seed: 0                   # the random directions' seed (fixed: the search is deterministic)

training:                     # HAPPO / D-HAPPO (model.md §10); HARL's HAPPO defaults where the paper is silent.
                              # One decision is one pulled task, in sub-steps (every UAV's j-th task of a slot
                              # together, in the nodes' admission order), each seeing its task and per
                              # destination what the slot's earlier admissions left there; the actor's head
                              # scores each destination from its row and the task's size and time to deadline,
                              # and D-HAPPO draws its latent afresh per decision. The designs measured against
                              # these on the validation episodes and rejected (an agent's tasks of a slot at
                              # once, log input scales, a head without the task, latents shared in a slot)
                              # are in docs/learners.md with the commit where their code last lived
  observation: paper          # model.md §10: what a decision sees. paper = Eq. 36's raw quantities for the
                              # task at hand (per destination the link's rate alone on its band, the
                              # distance, the compute queue W and the uploads admitted this slot, the CPU
                              # speed, its kind; the task's size and time to deadline; the UAV's position
                              # and its area's waiting tasks): the network has to learn what the greedy
                              # computes. derived = the env's completion and admission formulas evaluated
                              # per destination (upload at the share, slack, admissible, energy): a fixed
                              # rule on it (obs-rule) already scores what a learner scores; kept as the
                              # train_derived rows of the learners tables
  credit: agent               # model.md §10: whose reward a decision is credited with. agent = each
                              # UAV's own, the paper's R_n (Eq. 38 of the task it decided), the critic
                              # one value head per UAV; team = the mean over the UAVs, one value (the
                              # earlier default). Chosen on the validation episodes (docs/learners.md,
                              # "Credit, sample use and budget"): the same plateau, reached sooner
                              # (+3.5 points at 4,500 env-steps at 8 UAVs), the critic explaining
                              # 0.85-0.90 of the returns' variance against 0.68-0.76
  substep_gamma: 0.0          # model.md §10: discount between the decisions of one slot; gamma applies
                              # from a slot's last decision to the next slot's first. 0: a decision's
                              # return within its slot is its sub-step's reward (the task just decided,
                              # Eq. 38), chosen on the validation episodes over 0.9, 0.99 and 1, with
                              # either credit (docs/learners.md, "Credit, sample use and budget")
  n_envs: 3                   # episodes collected in parallel (BatchedEnv, no subprocesses); one update
                              # = one whole episode of each: n_envs * scenario.slots env-steps (HARL's
                              # n_rollout_threads x episode_length, here 3 x 100): ~27k decisions.
                              # Chosen on the validation episodes: 2, 3 and 4 reach the same plateau
                              # (within 0.2 points, docs/learners.md, "Training settings"); 3 keeps three
                              # episodes per update of each setting the six-UAV policy plays, at ~3/4
                              # of 4's cost
  total_env_steps: 10500      # env-steps of a run trained on one setting (one = one slot of one episode):
                              # 35 updates; the Fig. 5 policies (times their experiments.by_policy
                              # budget_scale at 8 and 10 UAVs) and every Fig. 4 run. Chosen with `python
                              # -m lain.bench learn` on the validation episodes so that every run is at
                              # its plateau (HAPPO's from ~7k, D-HAPPO's from ~6-8k; docs/learners.md). A policy trained over
                              # several settings: experiments.shared_env_steps
  ppo_epochs: 3               # chosen on the validation episodes (docs/learners.md, "Training settings"): with
                              # ~5-6k decisions per agent per update, HARL's 5 epochs did no better at
                              # ~1.2x the run's cost; used for actors and critic
  minibatch_size: 1024        # decisions (task: one task each; slot: an agent's slot) per actor
                              # minibatch, states per critic minibatch, of that agent's samples with an
                              # active task (HARL's active masks), ceil(n/1024) nearly equal parts per
                              # epoch. Table II's 128 is of the paper's one-task agent-steps; 1024 keeps
                              # an update's cost in line with its ~27k decisions (docs/learners.md, "Training
                              # settings")
  clip: 0.2                   # HARL default; also the value-loss clip (HARL uses one clip_param)
  gamma: 0.99                 # HARL default
  gae_lambda: 0.95            # HARL default
  entropy_coef: 0.01          # HARL default; times the entropy of an agent's joint action (sum over its
                              # active task slots), as its log-prob is the sum over those slots
  actor_lr: 1.0e-3            # D-HAPPO's (HAPPO's: by_method below); chosen on the validation episodes
                              # (docs/learners.md, "Training settings", "Credit, sample use and budget" and
                              # "The observation's arithmetic"): half the env-steps of 5e-4 to the plateau;
                              # 5e-4 (Fig. 4b's best; Table II's 1e-4 is the grid's low end) -0.4 +- 3.0 at
                              # D-HAPPO's plateau and slower; 2e-3 makes its validation curves dip by up
                              # to 5 points
  critic_lr: 5.0e-4           # HARL default
  hidden: 128                 # model.md §10
  activation: tanh            # model.md §10
  latent_dim: 32              # model.md §10
  diffusion_steps: 5          # model.md §10: K
  diffusion_loss_weight: 0.01 # model.md §10: small auxiliary weight (0 allowed) of L_diff (Eq. 40), whose target
                              # is the latent the action was decoded from, weighted by positive advantage
  max_grad_norm: 10.0         # HARL default
  huber_delta: 10.0           # HARL default (Huber value loss, clipped: use_clipped_value_loss)
  value_norm: true            # HARL default (ValueNorm, beta 0.99999)
  checkpoint_every_updates: 2 # and at the end; atomic writes; a rerun resumes from the checkpoint
  eval_every_updates: 3       # and at the end: the deterministic policy on the validation episodes
                              # (evaluation.validation_seed, evaluation.episodes) -> curve.csv val_*
                              # columns, what Fig. 4 and the convergence claims read (0: none)
  torch_threads: 1            # torch.set_num_threads: the nets are small, 2 threads gain nothing on 2 cores
  device: cpu                 # cpu | cuda | auto (cuda without CUDA is an error; auto falls back to cpu)
  by_method:                  # each learner's own settings over the ones above, chosen on the validation
                              # episodes for that learner (docs/learners.md, "The observation's arithmetic")
    happo: {actor_lr: 2.0e-3} # with the task in the head: +2.3 points at 4,500 env-steps at 8 UAVs, +7.3 at 2
                              # MHz, +0.9 at 10,500 at 10 UAVs; the plateau +0.2 to +1.4 (ties). D-HAPPO's
                              # validation curves dip with it (up to 5 points): it keeps 1e-3
    dhappo: {credit: team}    # with the task in the head, at 6 UAVs: the plateau +0.7 +- 0.7 over its own
                              # UAV's credit (+1.5 +- 1.0 over the earlier default), at 10,500 +0.8 +- 0.1;
                              # a tie at 8 UAVs, at 2 +1.0 +- 1.5; at 10 UAVs experiments.by_policy gives it
                              # its own UAV's

evaluation:
  seed: 1000                  # test episodes (Figs. 5-7) are drawn from this seed: the same for every method
  validation_seed: 2000       # validation episodes: every choice (random-mix's p, training settings) is
                              # made on these, never on the test episodes
  episodes: 16                # episodes per (method, setting); 95% intervals over them

sweeps:                       # Figs. 5-7 (model.md §11)
  fig5: {key: scenario.n_uavs, label: "Number of UAVs", values: [2, 4, 6, 8, 10], default: 6}
  fig6: {key: scenario.task.size_mean_mbit, label: "Mean task size (Mbit)",
         values: [0.3, 0.5, 0.7, 0.9, 1.1], default: 0.75}
  fig7: {key: scenario.channel.bandwidth_hz, label: "Bandwidth (Hz)",
         values: [2.0e6, 6.0e6, 1.0e7, 1.4e7, 1.8e7], default: 1.0e7}

experiments:                  # what the pipeline trains (lain/experiments.py)
  seeds: [0, 1, 2]            # training seeds per (method, setting): the independent unit of every
                              # interval drawn for a learned method (curves and Figs. 5-7)
  parallel_runs: 1            # Fig. 4 stages train their seeds this many at once (one process
                              # and one thread each; results equal sequential training). 1: `make
                              # repro` already runs one stage per core (JOBS=2 here); 2 suits JOBS=1
  policy_per: uav_count       # setting | uav_count (model.md §11). uav_count: one policy per number
                              # of UAVs (5 instead of 14 trained settings): the six-UAV policy
                              # `default` is trained over the default scenario and every Fig. 6
                              # task size and Fig. 7 bandwidth in turn and plays all of them. It
                              # is what lets every policy train to its plateau within the default
                              # budget (docs/budgets.md). setting: one policy per setting (the
                              # paper's reading; the paper profile)
  shared_env_steps: 24000     # env-steps of a policy trained over several settings (the six-UAV policy, over
                              # its ten in turn: 80 updates, eight per setting): on its default setting's
                              # validation episodes D-HAPPO was at its plateau from ~20k (docs/learners.md)
  derived_env_steps: 3000     # env-steps of a run on the derived features (train_derived): at the plateau
                              # after 1-3 updates (docs/learners.md)
  by_policy:                  # each trained policy's own settings, per learner, over training and
                              # training.by_method: training keys, and budget_scale (times the env-steps
                              # the policy trains for otherwise). A policy is named as its setting
                              # (lain.experiments); an entry for one the profile does not train applies to
                              # nothing. Each chosen on the validation episodes of that policy's setting,
                              # paired over 3 seeds (docs/learners.md, "Settings per trained policy"):
    fig5_2:                   # HAPPO at 2 UAVs: with lr 2e-3 the validation curve swings 2-3 points from
      happo: {actor_lr: 1.0e-3}   # one update to the next, and the final checkpoint lands on a swing
                              # (seeds 41.7-45.1); with 1e-3 45.1-45.4, the plateau +0.3 +- 2.2
    fig5_8:                   # twice the budget for HAPPO (21,000 env-steps: each actor sees fewer decisions
      happo: {budget_scale: 2.0}  # per update); D-HAPPO's curves still rise at 21,000: three times
      dhappo: {budget_scale: 3.0} # (31,500) +0.9 +- 0.1 over 21,000, level with HAPPO (92.3 against 92.1)
    fig5_10:                  # D-HAPPO with its own UAV's credit: +1.1 +- 0.8 at 15,000 env-steps over the
      happo: {budget_scale: 2.0}  # team's; with three times the budget (31,500) +1.0 +- 0.7 at the plateau,
      dhappo: {budget_scale: 3.0, credit: agent}  # 93.9, level with HAPPO's 94.1 at 21,000
  budget_study:               # does a longer budget change the standing? HAPPO and D-HAPPO on the default
                              # setting alone (as Fig. 4's default run), every seed, one run each trained to
                              # the largest factor x training.total_env_steps, its checkpoint kept at every
                              # factor (train_budget, evaluate_budget; figures/budget.png, two claims rows).
                              # Costs ~8 x (50 s + 135 s) per seed of one core on the slower machine: ~75
                              # core-minutes over 3 seeds (docs/budgets.md)
    factors: [1, 2, 4, 8]
  fig4_variants: [act_relu, act_sigmoid, act_selu, act_leaky_relu, lr_1e-4, lr_5e-4, lr_5e-3,
                  hid_64, hid_256, hid_512, hid_1024, lat_8, lat_16, lat_64, lat_128]
  fig4:                       # Fig. 4: D-HAPPO on the default setting, one change each (model.md §11)
    act_relu: {panel: activation, overrides: {training.activation: relu}}
    act_sigmoid: {panel: activation, overrides: {training.activation: sigmoid}}
    act_selu: {panel: activation, overrides: {training.activation: selu}}
    act_leaky_relu: {panel: activation, overrides: {training.activation: leaky_relu}}
    lr_1e-4: {panel: actor_lr, overrides: {training.actor_lr: 1.0e-4}}
    lr_5e-4: {panel: actor_lr, overrides: {training.actor_lr: 5.0e-4}}
    lr_5e-3: {panel: actor_lr, overrides: {training.actor_lr: 5.0e-3}}
    hid_64: {panel: hidden, overrides: {training.hidden: 64}}
    hid_256: {panel: hidden, overrides: {training.hidden: 256}}
    hid_512: {panel: hidden, overrides: {training.hidden: 512}}
    hid_1024: {panel: hidden, overrides: {training.hidden: 1024}}
    lat_8: {panel: latent_dim, overrides: {training.latent_dim: 8}}
    lat_16: {panel: latent_dim, overrides: {training.latent_dim: 16}}
    lat_64: {panel: latent_dim, overrides: {training.latent_dim: 64}}
    lat_128: {panel: latent_dim, overrides: {training.latent_dim: 128}}

robustness:                   # D-HAPPO's "robustness under uncertainties" (model.md §11): the default
                              # policy's checkpoints played, untrained on them, on the test episodes of
                              # the default setting shifted so (evaluate_shifted; lain/robustness.py).
                              # None may be a scenario any run trains on (an error names the shift)
  shifts:
    load_x1.3: {arrival_rate_factor: 1.3}   # every area's lambda_m x1.3 (24 -> 31.2 tasks per slot):
                              # no run trains on another arrival rate
    bandwidth_x0.7: {bandwidth_factor: 0.7} # B x0.7 (10 -> 7 MHz): between the six-UAV policy's
                              # trained 6 and 10 MHz (Fig. 7's values)
    layout_rot90: {rotate_deg: 90}          # the task areas and stations rotated 90 degrees about the
                              # region's centre: every distance between them the same, every position new

diversity:                    # D-HAPPO's "more diverse decision-making" (model.md §11; the diversity stage)
  latent_draws: 32            # latents z drawn per decision for D-HAPPO's mixture over z (HAPPO: none)
  seed: 0                     # the seed of those draws

profiles:                     # dotted overrides; `make repro PROFILE=smoke` selects one
  smoke:                      # CI: the whole pipeline in minutes; its numbers show that the stages run, not what they find
    evaluation.episodes: 2
    experiments.seeds: [0]
    experiments.fig4_variants: [act_relu, lat_16]
    scenario.slots: 50               # two auction epochs: an episode's every mechanism, at half the cost
    training.n_envs: 4
    training.hidden: 32              # small networks: a stage's cost is then mostly DVC, papermill and imports
    training.latent_dim: 8
    training.total_env_steps: 200    # one update per run (4 x 50): the pipeline and its outputs, not learning
    experiments.shared_env_steps: 200
    experiments.derived_env_steps: 200
    experiments.budget_study.factors: [1, 2]   # two updates per run: the study's stages and outputs
    training.checkpoint_every_updates: 1
    training.eval_every_updates: 1
    sweeps.fig5.values: [2, 6]
    sweeps.fig6.values: [1.1]
    sweeps.fig7.values: [1.8e7]
  default:                    # what `make repro` runs: 3 h 47 min at JOBS=2 on the slower 2-core machine, 87 stages
                              # (docs/budgets.md), the budget study's 8 among them (~1.5 h of its 7.5 h of stage time)
    # Fig. 4a with all five of the paper's activations (tanh, the default run; ReLU, sigmoid,
    # SELU, leaky ReLU): the paper finds tanh and ReLU best, and that is judged against each of
    # the other three, not sigmoid alone. Each of the two stages costs what a default-sized
    # Fig. 4 stage does (~500 s on the slower machine): ~+8 min of the pipeline at JOBS=2,
    # estimated. Without hidden 512 and 1024 (~10x and ~30x a default run's cost): Fig. 4's
    # runs are already ~half of the pipeline's time. The paper profile runs them.
    experiments.fig4_variants: [act_relu, act_sigmoid, act_selu, act_leaky_relu, lr_1e-4, lr_5e-4,
                                lr_5e-3, hid_64, hid_256, lat_8, lat_16, lat_64, lat_128]
  paper:                      # the paper's budget: 4M env-steps per run, 5 seeds (weeks on 2 cores)
    training.n_envs: 32
    training.total_env_steps: 4000000
    training.checkpoint_every_updates: 20
    experiments.shared_env_steps: 4000000
    experiments.by_policy: {}        # the paper's one budget and settings for every run
    experiments.seeds: [0, 1, 2, 3, 4]
    experiments.budget_study.factors: [1, 2]   # 8x the paper's budget would be 32M env-steps a run
    evaluation.episodes: 32
    experiments.policy_per: setting
