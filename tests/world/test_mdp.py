"""Module MDPs: the world and the module models agree; the two solvers agree."""

import numpy as np
import pytest
from scipy.special import softmax

from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.layout import sample_layout
from bayes_modirl.world.mdp import observed_transition_probability, q_learning, terminal_states
from bayes_modirl.world.walker import simulate

WEIGHTS = [(0.5, 0.3, 0.2), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.2, 0.2, 0.6)]


@pytest.fixture(scope="module")
def walks(qtables):
    """World transitions of several walkers, with the steps a single-object model can't see.

    A step is excluded for the object modules when the nearest object changes (another object
    becomes nearest, or a target is touched and vanishes).
    """
    cfg = qtables.config
    rng = np.random.default_rng(7)
    layouts = [sample_layout(cfg, rng) for _ in range(24)]
    eps = [simulate(layouts, np.array(w), 30.0, qtables, 300, rng) for w in WEIGHTS]
    s = np.concatenate([e.states for e in eps])  # (B, T, N)
    a = np.concatenate([e.actions for e in eps])
    xy = np.concatenate([e.xy for e in eps])
    touched = np.concatenate([e.touched_at["target"] for e in eps])
    lays = layouts * len(WEIGHTS)
    keep = np.ones(s[:, :-1].shape, bool)  # (B, T-1, N)
    for b, lay in enumerate(lays):
        for n, objs in ((0, lay.targets), (1, lay.obstacles)):
            d = np.hypot(*(objs[None] - xy[b, :-1, None]).transpose(2, 0, 1))  # (T, K)
            if n == 0:  # targets vanish once touched
                t_idx = np.arange(d.shape[0])[:, None]
                d = np.where((touched[b] >= 0) & (t_idx > touched[b]), np.inf, d)
            nearest = d.argmin(axis=1)
            keep[b, :, n] = nearest[1:] == nearest[:-1]
            if n == 0:
                keep[b, np.isin(np.arange(d.shape[0] - 1), touched[b]), n] = False
    return s, a, keep


def agreement(qtables, s, a, keep):
    """Fraction of observed transitions each module's model gives probability > 0."""
    frac = []
    for n in range(len(qtables.modules)):
        p = observed_transition_probability(
            qtables.transitions[n], s[:, :-1, n], a[:, :-1], s[:, 1:, n]
        )
        frac.append(float(np.mean(p[keep[..., n]] > 0)))
    return np.array(frac)


def assert_world_and_modules_agree(qtables, s, a, keep):
    frac = agreement(qtables, s, a, keep)
    assert np.all(frac > 0.995), dict(zip(qtables.modules, frac.round(4), strict=True))


def test_world_transitions_are_likely_under_module_models(qtables, walks):
    assert_world_and_modules_agree(qtables, *walks)


def test_mirrored_heading_convention_is_caught(qtables, walks):
    """A left/right mirror of the bearing bins (h -> 10 - h) must fail the same check."""
    s, a, keep = walks
    dist, head = np.divmod(s, 11)
    mirrored = dist * 11 + (10 - head)
    with pytest.raises(AssertionError):
        assert_world_and_modules_agree(qtables, mirrored, a, keep)


def test_mirrored_walkway_side_is_caught(qtables, walks):
    """A flipped sign of the walkway offset (ρ -> -ρ) must fail the check too."""
    s, a, keep = walks
    flipped = s.copy()
    dist, head = np.divmod(s[..., 2], 11)
    flipped[..., 2] = (10 - dist) * 11 + head
    frac = agreement(qtables, flipped, a, keep)
    assert frac[2] < 0.99
    with pytest.raises(AssertionError):
        assert_world_and_modules_agree(qtables, flipped, a, keep)


def test_transition_rows_are_distributions(qtables):
    T = qtables.transitions
    for n, m in enumerate(qtables.modules):
        live = ~terminal_states(m, qtables.config)
        assert np.allclose(T[n][:, live].sum(axis=-1), 1.0, atol=1e-5)


@pytest.mark.parametrize("rule", ["q-learning", "sarsa"])
def test_value_iteration_and_learning_agree(qtables, rule):
    """Greedy policies agree wherever the action values are not tied, and softmax policies
    at the package's default η are close everywhere.

    Far from every object the unit Q-values of the actions differ by less than the
    Monte Carlo noise, so the greedy action there is arbitrary; the comparison of greedy
    actions is restricted to states whose best and second-best action differ by more than
    2 % of the module's value range.
    """
    cfg: WorldConfig = qtables.config
    for n, m in enumerate(cfg.modules):
        vi = qtables.values[n]
        ql = q_learning(m, cfg, rule=rule, n_iterations=1000, seed=3)
        live = ~terminal_states(m, cfg)
        top2 = np.sort(vi, axis=1)[:, -2:]
        span = vi[live].max() - vi[live].min()
        clear = live & (top2[:, 1] - top2[:, 0] > 0.02 * span)
        assert clear.sum() >= 5
        agree = np.mean(vi.argmax(1)[clear] == ql.argmax(1)[clear])
        assert agree >= 0.95, (m, agree)
        assert np.mean(np.abs(vi - ql)[live]) < 0.02 * span, m
        tv = 0.5 * np.abs(softmax(30 * vi, 1) - softmax(30 * ql, 1)).sum(1)[live]
        assert tv.mean() < 0.15, (m, tv.mean())
