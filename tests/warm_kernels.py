"""`python tests/warm_kernels.py GROUP`: run every numba kernel of GROUP once, so that they are
compiled into lain/__pycache__ (numba's cache=True) before the tests start (tests/conftest.py,
pytest_sessionstart runs both groups at once): `learners`, one update of HAPPO and of D-HAPPO
with its validation (the env's, the decisions' and the actors' kernels); `heuristics`, one
episode of each compiled baseline. On a 4-slot scenario: numba compiles one specialisation per
argument type, not per array size, so a smoke run after these compiles nothing more (the cache
holds the same files after a smoke run as after this). It asserts nothing: the tests do."""
import sys
import tempfile

from lain.config import load_params, with_overrides
from lain.evaluate import evaluate
from lain.experiments import policy_params
from lain.marl import train

group = sys.argv[1]
smoke = load_params("params.yaml", profile="smoke")
tiny = with_overrides(smoke, {"scenario.slots": 4, "scenario.epoch_slots": 2,
                              "evaluation.episodes": 1})
if group == "learners":
    for method in ("happo", "dhappo"):
        params = policy_params(tiny, "default", method)
        one_update = params.training.n_envs * params.scenario.slots
        with tempfile.TemporaryDirectory() as out:
            train(method, with_overrides(params, {"training.total_env_steps": one_update}), 0,
                  out, progress=False)
elif group == "heuristics":
    for name in ("obs-rule", "coord-greedy", "lb-rbo"):
        evaluate(name, tiny, episodes=1, seed=0)
else:
    sys.exit(f"group: learners | heuristics, got {group!r}")
