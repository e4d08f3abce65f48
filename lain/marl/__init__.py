"""HAPPO and D-HAPPO learners (model.md §10): train(), checkpoints, and trained policies as offloaders.

Layout (HARL's separation): buffer.py (rollouts, GAE), actors.py (MLP and diffusion actors, one
interface), critic.py (V, value normalisation), happo.py (the sequential update), train.py (the
loop, curves, checkpoints), checkpoint.py (atomic, checked files), policy.py (checkpoint ->
offloader), bench.py (throughput), learn_bench.py (time to quality), study.py (settings
compared on the validation episodes), latent.py (what D-HAPPO's latent adds to a decision).
"""
from lain.marl.checkpoint import CheckpointError
from lain.marl.policy import LearnedOffloader, load_policy
from lain.marl.train import METHODS, TrainResult, train, train_seeds

__all__ = ["train", "train_seeds", "load_policy", "LearnedOffloader", "TrainResult",
           "CheckpointError", "METHODS"]
