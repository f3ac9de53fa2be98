"""World files and module objects: the world layer's extension point."""

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest

from bayes_modirl.errors import InputError
from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.encoders import encode_object
from bayes_modirl.world.geometry import Walkway, relative_polar
from bayes_modirl.world.layout import Layout, sample_layout
from bayes_modirl.world.modules import (
    MODULE_TYPES,
    Module,
    ObjectModule,
    Scene,
    register_module,
)
from bayes_modirl.world.qtables import compute_qtables
from bayes_modirl.world.trajectory import encode_trajectory
from bayes_modirl.world.walker import simulate
from bayes_modirl.world.worldfile import parse_world, read_world, world_toml

FOUR = """
[layout]
counts = { target = 10, coin = 6, obstacle = 10 }
[[modules]]
name = "target"
objects = "target"
reward = "collect"
[[modules]]
name = "coin"
objects = "coin"
reward = "collect"
gamma = 0.8
[[modules]]
name = "obstacle"
objects = "obstacle"
reward = "avoid"
[[modules]]
name = "walkway"
reward = "stay-on"
"""


def test_default_file_reads_back_as_the_default_world(tmp_path):
    path = tmp_path / "world.toml"
    path.write_text(world_toml())
    cfg = read_world(path)
    assert cfg == WorldConfig() and cfg.key() == WorldConfig().key()
    assert "# " in path.read_text()  # commented for the user


def test_every_field_round_trips(tmp_path):
    cfg = WorldConfig(
        turns_deg=(-20, 0, 20),
        step_length=0.3,
        n_heading_bins=7,
        contact_radius=0.25,
        walkway_width=0.8,
        object_spread=2.0,
        mc_samples=100,
        mc_seed=4,
    ).with_gamma((0.6, 0.95, 0.8))
    path = tmp_path / "w.toml"
    path.write_text(world_toml(cfg, comments=False))
    assert read_world(path) == cfg


def test_four_module_world():
    import tomllib

    cfg = parse_world(tomllib.loads(FOUR), "w.toml")
    assert cfg.module_names == ("target", "coin", "obstacle", "walkway")
    assert cfg.object_kinds == ("target", "coin", "obstacle")
    assert cfg.consumed_kinds == ("target", "coin")
    assert cfg.gamma == (0.9, 0.8, 0.9, 0.9)
    assert dict(cfg.object_counts) == {"target": 10, "coin": 6, "obstacle": 10}


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("stepsize = 0.1", r"w\.toml: unknown key 'stepsize'"),
        ("[walkway]\nwide = 1", r"w\.toml: unknown key walkway\.wide"),
        ("step_length = 'far'", r"w\.toml: step_length must be a number"),
        ('[[modules]]\nname = "a"\nreward = "teleport"', r"w\.toml: module 'a'.*teleport"),
        ('[[modules]]\nname = "a"', r"w\.toml: module 'a' has no reward key"),
        ('[[modules]]\nname = "a"\nreward = "collect"', r"w\.toml: module 'a'.*modules\.objects"),
        (
            '[[modules]]\nname = "a"\nreward = "stay-on"\n[[modules]]\nname = "a"\n'
            'reward = "stay-on"',
            r"w\.toml: module 'a': two modules are named 'a'",
        ),
        (
            '[layout]\ncounts = { gem = 3 }\n[[modules]]\nname = "w"\nreward = "stay-on"',
            r"w\.toml: .*layout\.counts names kind 'gem', which no module looks at",
        ),
        ('[[modules]]\nname = "w"\nreward = "stay-on"\nradius = 2', r"modules\.radius"),
    ],
)
def test_bad_world_files_name_the_file_and_key(tmp_path, text, match):
    path = tmp_path / "w.toml"
    path.write_text(text)
    with pytest.raises(InputError, match=match):
        read_world(path)


def test_unreadable_world_file(tmp_path):
    with pytest.raises(InputError, match="cannot read the world file"):
        read_world(tmp_path / "missing.toml")
    (tmp_path / "bad.toml").write_text("a = = 1")
    with pytest.raises(InputError, match=r"bad\.toml: not a valid TOML file"):
        read_world(tmp_path / "bad.toml")


def test_modules_may_have_different_numbers_of_states():
    cfg = WorldConfig(n_walkway_bins=7, mc_samples=200)
    assert cfg.module_states == (121, 121, 77)
    q = compute_qtables(cfg)
    assert q.values.shape == (3, 121, 5) and q.n_states == (121, 121, 77)
    assert np.all(q.values[2, 77:] == 0)  # padding
    with pytest.raises(InputError, match="different numbers of states"):
        _ = cfg.n_states


@dataclass(frozen=True)
class TwoNearest(Module):
    """A test module of a user's own: the nearer of the two nearest objects of a kind, and
    whether the second is also within 1 m (2 × the object states)."""

    name: str
    objects: str
    gamma: float = 0.9
    reward: ClassVar[str] = "two-nearest"

    def n_states(self, cfg):
        return 2 * (cfg.n_distance_bins + 1) * cfg.n_heading_bins

    def observe(self, scene: Scene, cfg):
        objs, alive = scene.kind(self.objects)
        d, b = relative_polar(scene.xy[:, None], scene.heading[:, None], objs)
        d = np.where(alive, d, np.inf)
        order = np.sort(d, axis=1)
        k = np.argmin(d, axis=1)
        rows = np.arange(len(d))
        near = encode_object(d[rows, k], np.where(np.isfinite(d[rows, k]), b[rows, k], 0), cfg)
        second = order[:, 1] < 1.0 if d.shape[1] > 1 else np.zeros(len(d), bool)
        return near + second * (self.n_states(cfg) // 2)

    def sample(self, states, cfg, rng):
        half = self.n_states(cfg) // 2
        base = ObjectModule("x", objects=self.objects, kind="avoid")
        flag = (np.asarray(states) >= half).astype(float)
        cont = base.sample(np.asarray(states) % half, cfg, rng)
        return np.concatenate([cont, flag[..., None]], axis=-1)

    def step(self, cont, action, cfg):
        base = ObjectModule("x", objects=self.objects, kind="avoid")
        nxt, s1, r = base.step(cont[..., :2], action, cfg)
        return (
            np.concatenate([nxt, cont[..., 2:]], axis=-1),
            s1 + (cont[..., 2] > 0) * (self.n_states(cfg) // 2),
            r,
        )


def test_a_module_of_ones_own_flows_through_everything(tmp_path):
    """Registered from Python, named in a world file: Q-tables, walker and encoder use it."""
    register_module("two-nearest", lambda **kw: TwoNearest(**kw))
    try:
        path = tmp_path / "w.toml"
        path.write_text(
            "[transitions]\nsamples = 100\n"
            '[[modules]]\nname = "pair"\nobjects = "obstacle"\nreward = "two-nearest"\n'
            '[[modules]]\nname = "walkway"\nreward = "stay-on"\n'
        )
        cfg = read_world(path)
        assert cfg.module_states == (242, 121)
        assert read_world(path).key() == cfg.key()  # hashable, cacheable
        assert "two-nearest" in world_toml(cfg)
        q = compute_qtables(cfg)
        assert q.values.shape == (2, 242, 5)
        rng = np.random.default_rng(0)
        layouts = [sample_layout(cfg, rng) for _ in range(3)]
        ep = simulate(layouts, np.array([0.5, 0.5]), 20.0, q, 80, rng)
        assert ep.states[..., 0].max() < 242 and ep.states[..., 1].max() < 121
        # the encoder observes the same states from the walked path
        enc = encode_trajectory(ep.xy[0], layouts[0], cfg, initial_heading=ep.heading[0, 0])
        assert np.array_equal(enc.states, ep.states[0])
        assert np.array_equal(enc.actions, ep.actions[0])
    finally:
        MODULE_TYPES.pop("two-nearest")


def test_walker_and_encoder_agree_in_a_four_module_world():
    import tomllib

    cfg = parse_world(tomllib.loads(FOUR + "\n"), "w.toml").replace(mc_samples=100)
    q = compute_qtables(cfg)
    rng = np.random.default_rng(2)
    layouts = [sample_layout(cfg, rng) for _ in range(2)]
    ep = simulate(layouts, np.array([0.3, 0.3, 0.2, 0.2]), 30.0, q, 150, rng)
    assert set(ep.touched_at) == {"target", "coin"}
    for b in range(2):
        enc = encode_trajectory(ep.xy[b], layouts[b], cfg, initial_heading=ep.heading[b, 0])
        assert np.array_equal(enc.states, ep.states[b])


def test_collected_objects_of_any_kind_vanish():
    """A coin collector touches its one coin once; afterwards it sees none (distance ∞)."""
    import tomllib

    cfg = parse_world(
        tomllib.loads(
            '[[modules]]\nname = "coin"\nobjects = "coin"\nreward = "collect"\n'
            "[transitions]\nsamples = 200"
        ),
        "w",
    )
    q = compute_qtables(cfg)
    lay = Layout(Walkway.straight(50, 1.5), {"coin": [[1.0, 0.0]]})
    ep = simulate(
        [lay], np.array([1.0]), 200.0, q, 30, np.random.default_rng(0),
        start_xy=np.zeros((1, 2)), start_heading=np.zeros(1),
    )  # fmt: skip
    t = ep.touched_at["coin"][0, 0]
    assert 0 <= t < 15
    far = cfg.n_distance_bins * cfg.n_heading_bins + cfg.n_heading_bins // 2
    assert np.all(ep.states[0, t + 1 :, 0] == far)


@pytest.mark.parametrize("n_kinds", [0, 9])
def test_one_to_ten_modules(n_kinds):
    """A walkway alone, and nine object kinds plus the walkway: simulated and re-encoded."""
    import tomllib

    text = "[transitions]\nsamples = 30\n"
    for k in range(n_kinds):
        reward = "collect" if k % 2 == 0 else "avoid"
        text += f'[[modules]]\nname = "m{k}"\nobjects = "kind{k}"\nreward = "{reward}"\n'
    text += '[[modules]]\nname = "walk"\nreward = "stay-on"\n'
    cfg = parse_world(tomllib.loads(text), "w.toml")
    assert len(cfg.modules) == n_kinds + 1
    q = compute_qtables(cfg)
    rng = np.random.default_rng(4)
    lay = sample_layout(cfg, rng)
    w = np.full(len(cfg.modules), 1 / len(cfg.modules))
    ep = simulate([lay], w, 20.0, q, 60, rng)
    enc = encode_trajectory(ep.xy[0], lay, cfg, initial_heading=ep.heading[0, 0])
    assert np.array_equal(enc.states, ep.states[0])
