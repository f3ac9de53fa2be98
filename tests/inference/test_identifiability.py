"""Identifiability checks: which data cannot identify the weights, and the warning they give."""

import warnings

import numpy as np
import pytest

from bayes_modirl.inference import fit_arrays
from bayes_modirl.inference.identifiability import (
    IdentifiabilityWarning,
    identifiability_problems,
)
from tests.inference.synthetic import dataset

NAMES = ("target", "obstacle", "walkway")


@pytest.fixture(scope="module")
def data():
    return dataset(81, 400, (0.5, 0.3, 0.2), 20.0)


def _problems(F, actions, eta_free, mask=None):
    return identifiability_problems(F, actions, mask, eta_free=eta_free, modules=NAMES)


@pytest.mark.parametrize("eta_free", [False, True])
def test_informative_data_raise_nothing(data, eta_free):
    F, actions = data
    assert _problems(F, actions, eta_free) == []
    assert _problems(F.astype(np.float32), actions, eta_free) == []


@pytest.mark.parametrize("eta_free", [False, True])
def test_a_module_without_action_differences(data, eta_free):
    F, actions = data
    F = F.copy()
    F[:, 1, :] = F[:, 1, :1]  # the obstacle module's values no longer depend on the action
    (msg,) = _problems(F, actions, eta_free)
    assert "'obstacle'" in msg and "no information about its weight" in msg
    assert ("not identified" in msg) == eta_free
    # the same in only some states is fine: other states identify the weight
    G = data[0].copy()
    G[::3, 1, :] = G[::3, 1, :1]
    assert _problems(G, actions, eta_free) == []


@pytest.mark.parametrize("eta_free", [False, True])
def test_a_module_that_tells_the_actions_apart_on_few_steps_is_named(data, eta_free):
    """Values that differ across the actions on 2 of 400 steps (0.5 %, walls no one comes
    near): named with the count; on 8 of 400 (2 %), nothing is said."""
    F, actions = data
    for keep, said in ((2, True), (8, False)):
        G = F.copy()
        G[keep:, 1, :] = G[keep:, 1, :1]
        problems = _problems(G, actions, eta_free)
        assert bool(problems) == said, problems
        if said:
            (msg,) = problems
            assert "'obstacle' tells the actions apart on only 2 of 400 steps (0.5 %)" in msg
            assert ("trade with eta" in msg) == eta_free


@pytest.mark.parametrize("eta_free", [False, True])
def test_a_module_whose_action_differences_are_round_off_is_silent(data, eta_free):
    """Differences of 1e-12 (round-off of computed Q-tables) carry no information either."""
    F, actions = data
    F = F.copy()
    F[:, 1, :] = F[:, 1, :1] + 1e-12 * np.random.default_rng(0).standard_normal(F[:, 1].shape)
    (msg,) = _problems(F, actions, eta_free)
    assert "'obstacle'" in msg and "no information about its weight" in msg


def test_two_silent_modules_with_eta_fixed_cannot_be_told_apart(data):
    F, actions = data
    F = F.copy()
    F[:, 0, :] = 1.0
    F[:, 1, :] = 2.0
    problems = _problems(F, actions, eta_free=False)
    assert len(problems) == 3
    assert "cannot separate the weights of 'target', 'obstacle'" in problems[-1]
    assert "'walkway'" not in problems[-1]


def test_linearly_dependent_modules(data):
    F, actions = data
    equal = F.copy()
    equal[:, 2] = F[:, 0] + 3.0  # same action differences: w_target and w_walkway trade freely
    for eta_free in (False, True):
        (msg,) = _problems(equal, actions, eta_free)
        assert "cannot separate the weights of 'target', 'walkway'" in msg
    scaled = F.copy()
    scaled[:, 2] = 2.0 * F[:, 0]
    # with eta free only beta is identified, and beta_target, beta_walkway trade off;
    # with eta fixed the simplex pins the split (w_t + 2 w_w and w_t + w_w are both known)
    assert len(_problems(scaled, actions, eta_free=True)) == 1
    assert _problems(scaled, actions, eta_free=False) == []


@pytest.mark.parametrize("eta_free", [False, True])
def test_a_demonstrator_who_always_takes_one_action(data, eta_free):
    F, _ = data
    problems = _problems(F, np.full(len(F), 2), eta_free)
    assert "all 400 observed actions are action 2" in problems[0]
    assert ("fix eta" in problems[0]) == eta_free


def test_separable_actions_with_eta_free(data):
    F, actions = data
    # each chosen action is the walkway module's favourite: beta = (0, 0, large) explains all
    best = F[:, 2].argmax(axis=1)
    assert any("separable" in p for p in _problems(F, best, eta_free=True))
    assert not any("separable" in p for p in _problems(F, best, eta_free=False))
    assert not any("separable" in p for p in _problems(F, actions, eta_free=True))


def test_padding_is_ignored(data):
    F, actions = data
    mask = np.arange(len(F)) < 300
    G = F.copy()
    G[300:] = 0.0  # padding rows carry no action differences
    assert _problems(G, actions, eta_free=True, mask=mask) == []


def test_fit_arrays_warns_and_reports(data):
    F, _ = data
    same = np.zeros(len(F), dtype=int)
    with pytest.warns(IdentifiabilityWarning, match="all 400 observed actions are action 0"):
        res = fit_arrays(F, same, method="mle", eta=20.0)
    assert res.summary["diagnostics"]["warnings"][0].startswith("all 400 observed actions")
    assert np.all(np.isfinite(res.summary["weights"]["mean"]))
    with warnings.catch_warnings():
        warnings.simplefilter("error", IdentifiabilityWarning)
        res = fit_arrays(F, data[1], method="mle", eta=20.0)
    assert res.summary["diagnostics"]["warnings"] == []
