"""`python tests/warm_kernels.py METHOD`: run every numba kernel a smoke run of METHOD uses (one
training update, its validations, and one evaluation episode of the compiled baselines), so that
they are compiled into lain/__pycache__ (numba's cache=True) before the tests start
(tests/conftest.py, pytest_sessionstart). It asserts nothing: the tests do."""
import sys
import tempfile

from lain.config import load_params, with_overrides
from lain.evaluate import evaluate
from lain.experiments import policy_params
from lain.marl import train

method = sys.argv[1]
smoke = load_params("params.yaml", profile="smoke")
params = policy_params(smoke, "default")
one_update = params.training.n_envs * params.scenario.slots
with tempfile.TemporaryDirectory() as out:
    train(method, with_overrides(params, {"training.total_env_steps": one_update}), 0, out,
          progress=False)
if method == "happo":                     # the other process compiles D-HAPPO's actors meanwhile
    for name in ("obs-rule", "coord-greedy", "lb-rbo"):
        evaluate(name, smoke, episodes=1, seed=0)
