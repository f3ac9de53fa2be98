"""Speed as part of the action: a world with ``speeds`` has a ``stop`` action and every turn
at each moving speed; its MDPs, walker and encoder agree; the default world is unchanged."""

import numpy as np
import pytest

from bayes_modirl.errors import InputError
from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.encoders import encode_object
from bayes_modirl.world.geometry import Walkway
from bayes_modirl.world.layout import Layout
from bayes_modirl.world.mdp import estimate_mdp, value_iteration
from bayes_modirl.world.modules import ObjectModule
from bayes_modirl.world.sparse import WorldCandidates
from bayes_modirl.world.trajectory import encode_timed, timed_actions
from bayes_modirl.world.worldfile import parse_world, world_toml

SPEEDS = WorldConfig(speeds=[0, 0.7, 1.4], step_seconds=0.4, step_length=0.4)


def test_the_actions_of_a_world_with_speeds():
    cfg = SPEEDS
    assert cfg.n_actions == 1 + 2 * 5
    assert cfg.action_labels[:3] == ("stop", "-30° at 0.7 m/s", "-15° at 0.7 m/s")
    assert cfg.action_labels[-1] == "+30° at 1.4 m/s"
    np.testing.assert_allclose(cfg.action_steps, [0.0] + [0.28] * 5 + [0.56] * 5)
    turns = np.deg2rad([-30, -15, 0, 15, 30])
    np.testing.assert_allclose(cfg.action_turns_rad, np.concatenate([[0.0], turns, turns]))
    # without a stop: every speed has every turn
    moving = WorldConfig(speeds=[0.5, 1.0], step_seconds=0.5, turns_deg=[-20, 0, 20])
    assert moving.n_actions == 6
    np.testing.assert_allclose(moving.action_steps, [0.25] * 3 + [0.5] * 3)


def test_the_default_world_is_the_one_without_speeds():
    default = WorldConfig()
    assert default == WorldConfig(speeds=())
    assert "speeds" not in default.to_dict() and "step_seconds" not in default.to_dict()
    assert default.n_actions == 5
    np.testing.assert_array_equal(default.action_turns_rad, default.turns_rad)
    np.testing.assert_array_equal(default.action_steps, np.full(5, default.step_length))
    assert default.action_labels[2] == "turn +0°"
    assert default.key() != SPEEDS.replace(step_length=default.step_length).key()


@pytest.mark.parametrize(
    "fields, message",
    [
        ({"speeds": [0.5], "step_seconds": 0.4}, "at least two speeds"),
        ({"speeds": [1.0, 0.5], "step_seconds": 0.4}, "increasing"),
        ({"speeds": [-1.0, 0.5], "step_seconds": 0.4}, "non-negative"),
        ({"speeds": [0.0, 1.0]}, "need step_seconds"),
        ({"step_seconds": 0.4}, "without speeds"),
    ],
)
def test_bad_speeds_are_one_error(fields, message):
    with pytest.raises(InputError, match=message):
        WorldConfig(**fields)


def test_a_world_file_with_speeds_reads_back_equal():
    import tomllib

    text = world_toml(SPEEDS)
    assert "speeds = [0, 0.7, 1.4]" in text and "step_seconds = 0.4" in text
    assert parse_world(tomllib.loads(text)) == SPEEDS
    assert "speeds" not in world_toml(WorldConfig())


def test_stop_keeps_the_state_and_a_faster_step_reaches_a_target_sooner():
    cfg = SPEEDS
    target = ObjectModule("target", objects="target", kind="collect")
    cont = np.array([[3.0, 0.0], [1.0, 0.4], [5.0, -0.3]])  # (distance, bearing)
    stop = cfg.action_labels.index("stop")
    nxt, _, _ = target.step(cont, np.full(3, stop), cfg)
    np.testing.assert_allclose(nxt, cont)
    slow, fast = (
        cfg.action_labels.index("+0° at 0.7 m/s"),
        cfg.action_labels.index("+0° at 1.4 m/s"),
    )
    ahead = np.array([[3.0, 0.0]])
    for a, walked in ((slow, 0.28), (fast, 0.56)):
        d, _, _ = target.step(ahead, np.array([a]), cfg)
        np.testing.assert_allclose(d[0], [3.0 - walked, 0.0], atol=1e-12)
    # the module's values: straight ahead at 2-3 m, fast beats slow beats stopping
    mdp = estimate_mdp(target, cfg, np.random.default_rng(0))
    q = value_iteration(mdp)  # (S, A)
    s = int(encode_object(np.array([2.5]), np.array([0.0]), cfg)[0])
    assert q[s, fast] > q[s, slow] > q[s, stop]
    # stopping is the identity on every state that is not terminal
    live = ~mdp.terminal
    np.testing.assert_allclose(mdp.transitions[stop][live][:, live], np.eye(live.sum()))


def test_timed_actions_read_speeds_turns_and_stops():
    cfg = SPEEDS
    h = np.deg2rad(15.0)
    # straight at 1.4 m/s, stop, turn left 15° at 0.7 m/s
    turned = [0.56 + 0.28 * np.cos(h), 0.28 * np.sin(h)]
    xy = np.array([[0.0, 0.0], [0.56, 0.0], [0.56, 0.0], turned])
    actions, heading = timed_actions(xy, 0.0, cfg)
    assert [cfg.action_labels[a] for a in actions] == [
        "+0° at 1.4 m/s", "stop", "+15° at 0.7 m/s",
    ]  # fmt: skip
    np.testing.assert_allclose(heading, [0.0, 0.0, 0.0, h])
    # without a stop action, standing still is the slowest speed straight ahead
    moving = WorldConfig(speeds=[0.7, 1.4], step_seconds=0.4, step_length=0.4)
    actions, heading = timed_actions(xy[:3], 0.3, moving)
    assert [moving.action_labels[a] for a in actions] == ["-15° at 1.4 m/s", "+0° at 0.7 m/s"]
    np.testing.assert_allclose(heading, [0.3, 0.0, 0.0])


def test_encoding_by_time_needs_no_heading_and_interpolates_between_samples():
    cfg = SPEEDS
    t = np.array([0.0, 0.2, 0.8, 1.2, 1.6])
    x = 1.4 * t  # 1.4 m/s along +x, sampled irregularly
    xy = np.stack([x, np.zeros_like(x)], axis=1)
    enc = encode_timed(xy, t, Layout(Walkway(np.array([[0.0, 0.0], [10.0, 0.0]]), 1.5)), cfg)
    # steps at 0, 0.4, ..., 1.6 s: the first fixes the heading, three remain
    assert len(enc.actions) == 3
    assert {cfg.action_labels[a] for a in enc.actions} == {"+0° at 1.4 m/s"}
    np.testing.assert_allclose(enc.xy[:, 0], [0.56, 1.12, 1.68])


def test_sparse_fits_refuse_a_world_with_speeds(qtables):
    with pytest.raises(InputError, match="speeds in its action set"):
        WorldCandidates(SPEEDS, qtables)
