"""docs/model.md says what the code does: the training numbers it quotes as ours are the ones
params.yaml ships, and every `lain/...py` file it names exists.

Each check is a phrase of docs/model.md with `<n>` where a number stands, or `<list>` where a
list of numbers stands ("64, 128, 256" or "512 and 1024"), and the params.yaml value it must
equal. Every occurrence of the phrase is checked, and the phrase must occur at least once: a
rewording of the page has to update its check here. Line breaks and runs of spaces in the page
count as one space.
"""
from __future__ import annotations

import re
from pathlib import Path

import pytest

from lain.config import learner_params, load_params

ROOT = Path(__file__).resolve().parents[1]
MODEL_MD = ROOT / "docs" / "model.md"
PARAMS = ROOT / "params.yaml"

pytestmark = pytest.mark.no_kernels              # reads text and params.yaml only

# A number as the page writes it: 1,024 / 10,500 / 0.99 / 1e-3.
NUMBER = r"\d{1,3}(?:,\d{3})+|\d+(?:\.\d+)?(?:e-?\d+)?"
LIST = rf"(?:{NUMBER})(?:(?:, | and )(?:{NUMBER}))*"

OURS = load_params(PARAMS, profile="default")      # what `make repro` runs
# The params a key is read from: "training.gamma" from OURS, "happo:training.actor_lr" from
# the params HAPPO trains with (training.by_method applied), "paper:..." from that profile.
VIEWS = {
    "": OURS,
    "happo": learner_params(OURS, "happo"),
    "dhappo": learner_params(OURS, "dhappo"),
    "smoke": load_params(PARAMS, profile="smoke"),
    "paper": load_params(PARAMS, profile="paper"),
}


def value(key: str):
    """The value at a dotted key, optionally "view:key" (VIEWS)."""
    view, _, path = key.rpartition(":")
    obj = VIEWS[view]
    for part in path.split("."):
        obj = obj[part] if isinstance(obj, dict) else getattr(obj, part)
    return obj


def fig4_values(profile: str, panel: str) -> list:
    """The values a Fig. 4 panel draws under a profile: D-HAPPO's own and its variants'."""
    p = VIEWS[profile]
    own = getattr(learner_params(p, "dhappo").training, panel)
    variants = [p.experiments.fig4[name] for name in p.experiments.fig4_variants]
    return [own] + [v.overrides[f"training.{panel}"] for v in variants if v.panel == panel]


def budget_at(n_uavs: int, method: str = "happo") -> float:
    """Env-steps of `method`'s Fig. 5 policy on n_uavs UAVs (trained alone on its setting)."""
    from lain.experiments import policy_params
    return policy_params(OURS, f"fig5_{n_uavs}", method).training.total_env_steps


# (phrase in docs/model.md, the params key it quotes, or a function giving the value)
CHECKS = [
    # §10, an update
    ("trains <n> epochs of minibatches", "training.ppo_epochs"),
    ("epochs of minibatches of <n> decisions", "training.minibatch_size"),
    ("clip(r, 1 +- <n>)", "training.clip"),
    ("plus entropy bonus <n> (Eq. 42)", "training.entropy_coef"),
    ("GAE (gamma <n>,", "training.gamma"),
    ("lambda <n>) on each UAV's own reward", "training.gae_lambda"),
    ("`gamma` (<n>) from a slot's last decision", "training.gamma"),
    ("`substep_gamma` = <n> (the default", "training.substep_gamma"),
    # §10, the diffusion actor
    ("latent z_K ~ N(0, I) of size <n>", "training.latent_dim"),
    ("K = <n> deterministic DDIM steps", "training.diffusion_steps"),
    # §10, training and its defaults
    ("one whole episode of each of <n> parallel episodes", "training.n_envs"),
    ("Defaults: hidden <n>,", "training.hidden"),
    ("tanh, latent <n>, K", "training.latent_dim"),
    ("K = <n>, actor lr", "training.diffusion_steps"),
    ("actor lr <n> for D-HAPPO", "dhappo:training.actor_lr"),
    ("and <n> for HAPPO, critic lr", "happo:training.actor_lr"),
    ("HAPPO trains with actor lr <n>", "happo:training.actor_lr"),
    ("critic lr <n>, Adam", "training.critic_lr"),
    ("gradient norm <n>", "training.max_grad_norm"),
    ("diffusion loss weight <n>", "training.diffusion_loss_weight"),
    ("better-than-average actions); weight <n>", "training.diffusion_loss_weight"),
    # §10, Decisions: the settings and the budgets
    ("*Actor lr <n> for D-HAPPO", "dhappo:training.actor_lr"),
    ("for D-HAPPO, <n> for HAPPO*", "happo:training.actor_lr"),
    ("beside D-HAPPO's <n>.", "dhappo:training.actor_lr"),
    ("<n> parallel episodes per update (~27k", "training.n_envs"),
    ("Minibatches of <n> decisions:", "training.minibatch_size"),
    ("and <n> keeps an update's cost", "training.minibatch_size"),
    ("<n> epochs: 2 slowed", "training.ppo_epochs"),
    ("was slower than <n>.", "training.critic_lr"),
    ("Budgets: <n> env-steps for a run trained on one setting", "training.total_env_steps"),
    ("twice that (<n>) at 8", lambda: budget_at(8)),
    ("twice that (<n>) at 8 and 10 UAVs", lambda: budget_at(10)),
    ("<n> for the six-UAV policy trained over ten settings", "experiments.shared_env_steps"),
    ("<n> for a run on the derived features", "experiments.derived_env_steps"),
    ("from four rows, validation's <n> episodes", "evaluation.episodes"),
    # §11
    ("mean and 95% band over the <n> training seeds", lambda: len(OURS.experiments.seeds)),
    ("actor lr {<list>}", lambda: fig4_values("", "actor_lr")),
    ("hidden {<list>} (the `paper` profile", lambda: fig4_values("", "hidden")),
    ("the `paper` profile adds <list>, about",
     lambda: sorted(set(fig4_values("paper", "hidden")) - set(fig4_values("", "hidden")))),
    ("latent {<list>}, one change", lambda: fig4_values("", "latent_dim")),
    ("`training.total_env_steps` (<n> env-steps)", "training.total_env_steps"),
    ("<n> test episodes per (method, setting)", "evaluation.episodes"),
    ("`smoke` (CI): the whole pipeline in minutes, <n> env-steps per run",
     "smoke:training.total_env_steps"),
    ("one update of <n> episodes", "smoke:training.n_envs"),
    ("episodes of <n> slots), one seed", "smoke:scenario.slots"),
    ("one seed, <n> evaluation episodes", "smoke:evaluation.episodes"),
    ("<n> env-steps per run with", "paper:training.total_env_steps"),
    ("with <n> parallel episodes per update", "paper:training.n_envs"),
    ("episodes per update, <n> seeds", lambda: len(VIEWS["paper"].experiments.seeds)),
    ("seeds, <n> evaluation episodes", "paper:evaluation.episodes"),
]


def page() -> str:
    return " ".join(MODEL_MD.read_text().split())


def pattern(phrase: str) -> re.Pattern:
    """The phrase as a regex, its one `<n>` or `<list>` captured."""
    assert phrase.count("<n>") + phrase.count("<list>") == 1, phrase
    escaped = re.escape(phrase)
    return re.compile(escaped.replace("<n>", f"({NUMBER})").replace("<list>", f"({LIST})"))


def numbers(text: str) -> list[float]:
    return sorted({float(x.replace(",", "")) for x in re.findall(NUMBER, text)})


def expected(source) -> list[float]:
    v = source() if callable(source) else value(source)
    return sorted({float(x) for x in v}) if isinstance(v, (list, tuple, set)) else [float(v)]


@pytest.mark.parametrize("phrase, source", CHECKS, ids=[c[0] for c in CHECKS])
def test_model_md_quotes_params(phrase, source):
    found = [numbers(m) for m in pattern(phrase).findall(page())]
    assert found, f"docs/model.md no longer says {phrase!r}: reword this check with it"
    want = expected(source)
    for got in found:
        assert got == pytest.approx(want), (
            f"docs/model.md says {phrase!r} with {got}, params.yaml has {want} ({source!r})")


def test_model_md_names_existing_files():
    """Every lain/...py path the page names exists."""
    named = sorted(set(re.findall(r"\blain/[\w/]+\.py\b", MODEL_MD.read_text())))
    assert named
    missing = [p for p in named if not (ROOT / p).is_file()]
    assert not missing, f"docs/model.md names files that do not exist: {missing}"
