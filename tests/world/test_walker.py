"""Paper Fig. 2 as measured statistics of the simulated walker."""

import numpy as np
import pytest

from bayes_modirl.world.layout import sample_layout
from bayes_modirl.world.walker import simulate

N_LAYOUTS = 40


@pytest.fixture(scope="module")
def behaviour(qtables):
    rng = np.random.default_rng(11)
    layouts = [sample_layout(qtables.config, rng) for _ in range(N_LAYOUTS)]
    out = {}
    for name, w in {"mixed": (0.5, 0.3, 0.2), "target": (1, 0, 0), "obstacle": (0, 1, 0)}.items():
        ep = simulate(layouts, np.array(w, float), 30.0, qtables, 300, rng)
        out[name] = {
            "on_walkway": ep.on_walkway.mean(axis=1),
            "touched": ep.targets_touched.astype(float),
            "contacts": ep.obstacle_contacts.astype(float),
        }
    return out


def clearly_greater(a, b, z=3.0):
    """Mean of a exceeds mean of b by more than z standard errors of the difference."""
    se = np.sqrt(a.var(ddof=1) / len(a) + b.var(ddof=1) / len(b))
    return a.mean() - b.mean() > z * max(se, 1e-12)


def test_mixed_weights_stay_on_the_walkway(behaviour):
    mixed = behaviour["mixed"]["on_walkway"]
    assert clearly_greater(mixed, behaviour["target"]["on_walkway"])
    assert clearly_greater(mixed, behaviour["obstacle"]["on_walkway"])


def test_target_only_collects_more_targets_than_obstacle_only(behaviour):
    assert clearly_greater(behaviour["target"]["touched"], behaviour["obstacle"]["touched"])


def test_obstacle_only_collides_least(behaviour):
    for other in ("mixed", "target"):
        assert clearly_greater(behaviour[other]["contacts"], behaviour["obstacle"]["contacts"])


def test_same_seed_same_walk(qtables):
    runs = []
    for _ in range(2):
        rng = np.random.default_rng(5)
        lay = [sample_layout(qtables.config, rng)]
        runs.append(simulate(lay, np.array([0.4, 0.3, 0.3]), 20.0, qtables, 50, rng))
    assert np.array_equal(runs[0].xy, runs[1].xy)
    assert np.array_equal(runs[0].states, runs[1].states)


def test_touched_targets_vanish(qtables):
    """A walker aimed at a single target touches it once; afterwards it sees no target."""
    from bayes_modirl.world.geometry import Walkway
    from bayes_modirl.world.layout import Layout

    lay = Layout(Walkway.straight(50, 1.5), {"target": [[1.0, 0.0]], "obstacle": np.zeros((0, 2))})
    ep = simulate(
        [lay],
        np.array([1.0, 0.0, 0.0]),
        200.0,
        qtables,
        30,
        np.random.default_rng(0),
        start_xy=np.zeros((1, 2)),
        start_heading=np.zeros(1),
    )
    t = ep.touched_at["target"][0, 0]
    assert 0 <= t < 15
    assert np.all(ep.states[0, t + 1 :, 0] == 10 * 11 + 5)  # distance ∞, bearing 0


def test_walkway_follower_follows_a_polyline(qtables):
    """With walkway weight only, the walker stays on an L-shaped walkway round the corner."""
    from bayes_modirl.world.geometry import Walkway
    from bayes_modirl.world.layout import sample_layout

    bend = Walkway(np.array([[0.0, 0.0], [15.0, 0.0], [15.0, 25.0]]), 1.5)
    rng = np.random.default_rng(2)
    lays = [sample_layout(qtables.config, rng, walkway=bend) for _ in range(8)]
    ep = simulate(lays, np.array([0.0, 0.0, 1.0]), 30.0, qtables, 250, rng)
    assert ep.on_walkway.mean() > 0.95
    assert np.all(ep.xy[:, -1, 1] > 5.0)  # went round the corner, northwards


def test_action_bias_shifts_the_choices_by_its_log_odds(qtables):
    """With all weight on a module whose values barely differ between actions far from any
    object, a +1.5 nats bias on going straight multiplies its odds by about e^1.5."""
    cfg = qtables.config
    rng = np.random.default_rng(3)
    lay = [sample_layout(cfg, rng, counts={"target": 0}) for _ in range(40)]
    w = np.array([1.0, 0.0, 0.0])  # no target left: the target module sees nothing
    straight = cfg.turns_deg.index(0.0)
    bias = np.zeros(cfg.n_actions)
    bias[straight] = 1.5
    plain = simulate(lay, w, 10.0, qtables, 100, np.random.default_rng(1))
    biased = simulate(lay, w, 10.0, qtables, 100, np.random.default_rng(1), action_bias=bias)
    p0 = np.mean(plain.actions == straight)
    p1 = np.mean(biased.actions == straight)
    n = plain.actions.size
    odds = (p1 / (1 - p1)) / (p0 / (1 - p0))
    assert abs(p0 - 1 / cfg.n_actions) < 4 * np.sqrt(0.2 * 0.8 / n)  # uniform without it
    # log odds ratio within 4 standard errors of 1.5 (4 actions share the rest equally)
    se = np.sqrt(1 / (n * p1 * (1 - p1)) + 1 / (n * p0 * (1 - p0)))
    assert abs(np.log(odds) - 1.5) < 4 * se
    zero = simulate(lay, w, 10.0, qtables, 100, np.random.default_rng(1), action_bias=0 * bias)
    assert np.array_equal(zero.actions, plain.actions)


def test_nearest_object_is_the_loop_over_the_objects():
    """Distance and bearing of the nearest live object against a plain loop (hypot,
    arctan2 relative to the heading, wrapped into [-π, π)); inf and 0 with none alive."""
    from bayes_modirl.world.walker import nearest_object

    rng = np.random.default_rng(0)
    B, K = 300, 6
    xy = rng.normal(size=(B, 2)) * 3
    heading = rng.uniform(-np.pi, np.pi, B)
    objects = rng.normal(size=(B, K, 2)) * 3
    alive = rng.random((B, K)) < 0.6
    alive[:5] = False
    dist, bearing = nearest_object(xy, heading, objects, alive)
    for b in range(B):
        live = [k for k in range(K) if alive[b, k]]
        if not live:
            assert dist[b] == np.inf and bearing[b] == 0.0
            continue
        d = [np.hypot(*(objects[b, k] - xy[b])) for k in live]
        k = live[int(np.argmin(d))]
        v = objects[b, k] - xy[b]
        want = (np.arctan2(v[1], v[0]) - heading[b] + np.pi) % (2 * np.pi) - np.pi
        assert dist[b] == pytest.approx(min(d), rel=1e-12)
        assert bearing[b] == pytest.approx(want, abs=1e-12)
