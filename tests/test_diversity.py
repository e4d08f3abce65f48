"""The decision-diversity measure (lain.tools.latent): per-decision action entropy, the latent's
mutual information, pooled over agents, against values computed by hand on tiny cases."""
import math

import pytest
import torch

from lain.marl.actors import ActorOut
from lain.tools.latent import decision_measures, latent_information, pooled

pytestmark = pytest.mark.no_kernels        # runs none of lain's numba kernels (tests/conftest.py)

LN2 = math.log(2)


def test_a_latent_free_categorical_by_hand():
    # p = (1/2, 1/4, 1/4, 0): H = 1/2 ln 2 + 2 x 1/4 ln 4 = 1.5 ln 2; no latent, no information
    p = torch.tensor([[0.5, 0.25, 0.25, 0.0]]).repeat(3, 1)
    got = latent_information(lambda z: p, 3, 0, 1, torch.Generator().manual_seed(0))
    assert got["entropy"] == pytest.approx(1.5 * LN2)
    assert got["mutual_information"] == 0.0 and got["tv_deterministic"] == 0.0
    assert got["argmax_flips"] == 0.0 and got["decisions"] == 3


def test_a_latent_that_picks_the_action_carries_all_of_the_entropy():
    # z > 0 -> destination 0 surely, else destination 1: the mixture is (1/2, 1/2) up to the
    # draws' luck (H = ln 2 - 2 e^2 for a share 1/2 + e), each p_z has entropy 0, so I(a; z | o)
    # = H; z = 0 (the deterministic policy) picks destination 1
    def probs_of(z):
        first = (z[:, 0] > 0).float()
        return torch.stack([first, 1 - first], -1)
    got = latent_information(probs_of, 2, 1, 4000, torch.Generator().manual_seed(0))
    assert got["entropy"] == pytest.approx(LN2, abs=2e-3)
    assert got["mutual_information"] == pytest.approx(got["entropy"])
    assert got["tv_deterministic"] == pytest.approx(0.5, abs=0.03)
    assert got["argmax_flips"] == pytest.approx(0.5, abs=0.03)


class FixedLogits(torch.nn.Module):
    """An actor without a latent whose logits are the same for every decision: (D,)."""
    noise_dim = 0

    def __init__(self, logits):
        super().__init__()
        self.logits = torch.as_tensor(logits, dtype=torch.float32)

    def forward(self, obs, noise=None):
        return ActorOut(self.logits.expand(len(obs), -1)[..., None])      # (n, D, 1)


def test_the_entropy_is_over_the_allowed_destinations_only():
    # equal logits: uniform over what the mask allows, ln(allowed); two decisions allowing 2
    # and 4 of 4 destinations: mean (ln 2 + ln 4) / 2 = 1.5 ln 2
    allowed = torch.tensor([[True, True, False, False], [True, True, True, True]])
    got = decision_measures(FixedLogits([0.0] * 4), torch.zeros(2, 5), allowed, 32,
                            torch.Generator().manual_seed(0))
    assert got["entropy"] == pytest.approx(1.5 * LN2)
    assert got["mutual_information"] == 0.0 and got["draws"] == 1    # no latent: one draw


def test_a_softmax_by_hand():
    # logits (ln 2, 0, 0): p = (1/2, 1/4, 1/4), as above
    got = decision_measures(FixedLogits([LN2, 0.0, 0.0]), torch.zeros(1, 5),
                            torch.ones(1, 3, dtype=torch.bool), 1, torch.Generator())
    assert got["entropy"] == pytest.approx(1.5 * LN2, rel=1e-6)


def test_agents_pool_by_their_number_of_decisions():
    rows = [{"decisions": 1, "entropy": 0.0, "mutual_information": 0.0, "tv_deterministic": 0.0,
             "argmax_flips": 0.0},
            {"decisions": 3, "entropy": LN2, "mutual_information": 0.4, "tv_deterministic": 0.2,
             "argmax_flips": 0.1}]
    got = pooled(rows)
    assert got["decisions"] == 4
    assert got["entropy"] == pytest.approx(0.75 * LN2)
    assert got["mutual_information"] == pytest.approx(0.3)
    assert math.isnan(pooled([])["entropy"])
