"""Command-line tools around the learners, outside the algorithm: the training-throughput
benchmark (train_bench), time to quality on the validation episodes (learn_bench), training
settings compared on the validation episodes (study), what D-HAPPO's latent adds to a decision
(latent)."""
