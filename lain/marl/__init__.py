"""HAPPO and D-HAPPO learners (model.md §10): train(), checkpoints, and trained policies as offloaders.

Layout (HARL's runner / algorithm / buffer): train.py (the runner: the loop, validation curves,
checkpoints and resume), happo.py (the sequential update), rollout.py (what an update learns
from: the rollout, the reward each decision is credited with, GAE); actors.py (MLP and
diffusion actors, one interface, and the sizes that rebuild them), critic.py (V, value
normalisation), acting.py (the actors deciding a slot's tasks, in training and as an offloader),
checkpoint.py (atomic, checked files); speed/ (the compiled acting, tanh, flat parameters).
The tools around them (benchmarks, studies) are in lain/tools.
"""
from lain.marl.acting import LearnedOffloader, load_policy
from lain.marl.checkpoint import CheckpointError
from lain.marl.train import METHODS, TrainResult, train, train_seeds

__all__ = ["train", "train_seeds", "load_policy", "LearnedOffloader", "TrainResult",
           "CheckpointError", "METHODS"]
