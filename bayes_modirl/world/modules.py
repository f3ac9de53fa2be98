"""Modules: the extension point of the world layer.

A *module* is one component goal of the walker. It is an object with

* ``name`` (used as the ``s_<name>`` column of ``steps.csv`` and in ``--weights name=value``);
* ``objects``: the ``layout.csv`` kind it looks at (``None`` if it looks at none);
* ``gamma``: its discount factor;
* :meth:`Module.n_states`: how many states it has;
* :meth:`Module.observe`: its state encoder, from the walkers' poses and the scene
  (layout objects, walkway) to a state index;
* :meth:`Module.sample` and :meth:`Module.step`: its egocentric kinematics, from which the
  MDP builder estimates its transition model and unit reward by Monte Carlo
  (:func:`~bayes_modirl.world.mdp.estimate_mdp`);
* :meth:`Module.terminal`: states after which it ends (a collected object);
* ``consumes``: whether objects of its kind vanish once touched;
* :meth:`Module.to_dict`: its parameters, which name the cached Q-tables and write it back to a
  world file.

The MDP builder, the walker, the encoder and the Q-table solvers loop over a configuration's
modules and never name one. The default world's three modules are instances of the two classes
here: :class:`ObjectModule` (``reward = "collect"`` or ``"avoid"``) and :class:`WalkwayModule`
(``reward = "stay-on"``). A module of one's own is a subclass of :class:`Module`; register it
with :func:`register_module` to use it from a world file by its ``reward`` key.

Conventions shared with :mod:`~bayes_modirl.world.geometry`: positive turns and bearings are to
the left; the walkway's signed distance is positive on its left.
"""

from __future__ import annotations

import abc
import dataclasses
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from bayes_modirl.errors import InputError
from bayes_modirl.world.encoders import (
    encode_object,
    encode_walkway,
    heading_edges,
    object_distance_edges,
    split_state,
    walkway_distance_edges,
)
from bayes_modirl.world.geometry import Walkway, advance, relative_polar

if TYPE_CHECKING:
    from bayes_modirl.world.config import WorldConfig

_LINE = Walkway(np.array([[-1e4, 0.0], [1e4, 0.0]]), 1.0)  # an endless straight centre line


@dataclass(frozen=True)
class Scene:
    """What B walkers see at one moment: their poses, the layout's objects, the walkway.

    Attributes
    ----------
    xy
        Walker positions, shape (B, 2).
    heading
        Headings in radians, shape (B,).
    objects
        Object centres per layout kind, each of shape (B, K, 2) (padding rows are ``nan``).
    alive
        Which objects exist per kind (not padding, not yet consumed), each of shape (B, K).
    walkways
        Distinct walkways (empty when the layouts have none).
    walkway_index
        Which walkway each walker is on, shape (B,) int.
    companion
        Per kind, which objects walk in the walker's group, each of shape (B, K) bool
        (none when absent).
    """

    xy: np.ndarray
    heading: np.ndarray
    objects: Mapping[str, np.ndarray]
    alive: Mapping[str, np.ndarray]
    walkways: tuple[Walkway, ...] = ()
    walkway_index: np.ndarray | None = None
    companion: Mapping[str, np.ndarray] = field(default_factory=dict)

    def kind(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Objects (B, K, 2) and alive mask (B, K) of a kind; K = 0 when the kind is absent."""
        if name in self.objects:
            return self.objects[name], self.alive[name]
        B = len(self.xy)
        return np.zeros((B, 0, 2)), np.zeros((B, 0), bool)

    def companions(self, name: str) -> np.ndarray:
        """Which objects of a kind walk in the walker's group, shape (B, K) bool."""
        if name in self.companion:
            return self.companion[name]
        return np.zeros(self.kind(name)[1].shape, bool)

    def walkway_frame(self) -> tuple[np.ndarray, np.ndarray]:
        """Signed distance ρ (B,) to each walker's walkway and its direction (B,) in radians."""
        if not self.walkways or self.walkway_index is None:
            raise InputError("a module needs the walkway, but the layout has none ('path' rows)")
        rho = np.empty(len(self.xy))
        direction = np.empty(len(self.xy))
        for i, w in enumerate(self.walkways):
            sel = self.walkway_index == i
            rho[sel], direction[sel] = w.locate(self.xy[sel])
        return rho, direction


def nearest_object(
    xy: np.ndarray, heading: np.ndarray, objects: np.ndarray, alive: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Distance and bearing of the nearest live object.

    Parameters
    ----------
    xy
        Walker positions, shape (B, 2).
    heading
        Headings, shape (B,).
    objects
        Object centres, shape (B, K, 2) (padded).
    alive
        Which objects exist, shape (B, K) bool.

    Returns
    -------
    distance : numpy.ndarray
        Shape (B,); ``inf`` where no object is alive.
    bearing : numpy.ndarray
        Shape (B,); 0 where no object is alive.
    """
    if objects.shape[1] == 0:
        return np.full(len(xy), np.inf), np.zeros(len(xy))
    # squared distances to find the nearest (np.hypot, exact but slow, for it alone)
    dx = objects[..., 0] - xy[:, :1]
    dy = objects[..., 1] - xy[:, 1:]
    k = np.argmin(np.where(alive, dx * dx + dy * dy, np.inf), axis=1)
    rows = np.arange(len(xy))
    nearest = objects[rows, k]
    dist = np.where(alive[rows, k], np.hypot(*(nearest - xy).T), np.inf)
    _, bear = relative_polar(xy, heading, nearest)  # the nearest one's bearing only
    return dist, np.where(np.isfinite(dist), bear, 0.0)


def _uniform_in_bins(
    states: np.ndarray,
    cfg: WorldConfig,
    rng: np.random.Generator,
    distance_edges: np.ndarray,
    *,
    by_area: bool,
) -> np.ndarray:
    """(distance, angle), shape (..., 2), uniform inside the bins of the states
    ``distance_bin × n_heading_bins + heading_bin``, shape (...).

    ``distance_edges`` (bins, 2) holds the ends of each distance bin. The angle is uniform
    in its heading bin, the distance uniform by area of the polar sector (``by_area``) or by
    length (drawn in that order).
    """
    dist_bin, head_bin = split_state(np.asarray(states), cfg)
    h = heading_edges(cfg)[head_bin]
    angle = rng.uniform(h[..., 0], h[..., 1])
    u = rng.uniform(size=np.shape(dist_bin))
    e = distance_edges[dist_bin]
    if by_area:
        radial = np.sqrt(e[..., 0] ** 2 + u * (e[..., 1] ** 2 - e[..., 0] ** 2))
    else:
        radial = e[..., 0] + u * (e[..., 1] - e[..., 0])
    return np.stack([radial, angle], axis=-1)


class Module(abc.ABC):
    """Interface of a module (see the module docstring). Subclasses are frozen dataclasses.

    Subclasses set the class attribute ``reward`` (the world file's key for them) and the
    fields ``name`` and ``gamma``; ``objects`` and ``consumes`` default to none.
    """

    reward: ClassVar[str]
    name: str
    gamma: float
    objects: str | None = None

    @property
    def consumes(self) -> bool:
        """Whether objects of :attr:`objects` vanish once the walker touches them."""
        return False

    @property
    def needs_walkway(self) -> bool:
        """Whether :meth:`observe` needs the layout's walkway."""
        return False

    @abc.abstractmethod
    def n_states(self, cfg: WorldConfig) -> int:
        """Number of states ``S`` of this module under a configuration."""

    def terminal(self, cfg: WorldConfig) -> np.ndarray:
        """Terminal states, shape (S,) bool (none by default)."""
        return np.zeros(self.n_states(cfg), bool)

    @abc.abstractmethod
    def observe(self, scene: Scene, cfg: WorldConfig) -> np.ndarray:
        """State index of every walker in a scene, shape (B,) int."""

    def sample(self, states: np.ndarray, cfg: WorldConfig, rng: np.random.Generator) -> np.ndarray:
        """Continuous egocentric configurations drawn uniformly inside the given states: by
        default (distance, angle) in the bins of :attr:`distance_edges`, uniform by area of
        the polar sector where :attr:`by_area`, else by length times angle.

        Parameters
        ----------
        states
            State indices, any shape (...).
        cfg
            World configuration.
        rng
            Random generator.

        Returns
        -------
        numpy.ndarray
            Shape (..., D): whatever :meth:`step` takes.
        """
        edges = self.distance_edges(cfg)
        return _uniform_in_bins(states, cfg, rng, edges, by_area=self.by_area)

    #: The ends of each distance bin, ``cfg -> (bins, 2)``, and whether :meth:`sample`
    #: draws uniformly by area (objects around the walker) or by length (a line beside it).
    distance_edges: ClassVar[Callable[[WorldConfig], np.ndarray]]
    by_area: ClassVar[bool] = True

    @staticmethod
    def motion(
        cont: np.ndarray, action: np.ndarray, cfg: WorldConfig
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The two coordinates of configurations (..., 2) and each action's turn (rad) and
        distance walked (m), each shape (...)."""
        action = np.asarray(action)
        return cont[..., 0], cont[..., 1], cfg.action_turns_rad[action], cfg.action_steps[action]

    @abc.abstractmethod
    def step(
        self, cont: np.ndarray, action: np.ndarray, cfg: WorldConfig
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Move the walker by one action in the module's egocentric frame.

        Parameters
        ----------
        cont
            Continuous configurations, shape (..., D) as from :meth:`sample`.
        action
            Action indices, shape broadcastable to (...).
        cfg
            World configuration.

        Returns
        -------
        next_cont : numpy.ndarray
            Shape (..., D).
        next_state : numpy.ndarray
            Shape (...), state indices after the step.
        reward : numpy.ndarray
            Shape (...), the unit reward of the transition.
        """

    def to_dict(self) -> dict[str, Any]:
        """The module as world-file keys: ``name``, ``reward``, its fields (``objects``...)."""
        fields = dataclasses.asdict(self)  # type: ignore[call-overload]
        return {"name": fields.pop("name"), "reward": self.reward, **fields}


@dataclass(frozen=True)
class ObjectModule(Module):
    """A module that sees the nearest object of one layout kind (paper §5).

    State: contact (distance < ``contact_radius``) or one of ``n_distance_bins``
    log-compressed distance bins, times ``n_heading_bins`` bearing bins. With no object of its
    kind left, it sees distance ∞ (the farthest bin) at bearing 0.

    Attributes
    ----------
    name
        Module name.
    objects
        The layout kind it looks at.
    kind
        ``"collect"``: +1 on entering contact, after which the object vanishes (contact states
        are terminal); ``"avoid"``: +1 for every step that does not end in contact.
    gamma
        Discount factor.
    companions
        Objects that walk in the walker's group (``Layout.groups``): ``"include"`` (seen
        like any other), ``"exclude"`` (not seen) or ``"only"`` (the only ones seen: a
        module of their own).
    radius
        Contact at this distance (m) instead of ``contact_radius``, e.g. a destination
        reached within a metre: the module sees the distance less ``radius −
        contact_radius`` (at least 0). ``None``: the world's contact radius.
    """

    name: str
    objects: str
    kind: str = "collect"
    gamma: float = 0.9
    companions: str = "include"
    radius: float | None = None
    reward: ClassVar[str] = "object"
    distance_edges = staticmethod(object_distance_edges)

    def __post_init__(self) -> None:
        if self.kind not in ("collect", "avoid"):
            raise InputError(f"module {self.name!r}: kind must be collect or avoid")
        if self.companions not in ("include", "exclude", "only"):
            raise InputError(
                f"module {self.name!r}: companions must be include, exclude or only, "
                f"got {self.companions!r}"
            )
        if self.radius is not None and not (
            isinstance(self.radius, int | float) and np.isfinite(self.radius) and self.radius > 0
        ):
            raise InputError(
                f"module {self.name!r}: radius must be a positive number of metres, "
                f"got {self.radius!r}"
            )
        if not isinstance(self.objects, str) or not self.objects:
            raise InputError(
                f"reward {self.kind!r} needs key modules.objects (the layout kind it looks at)"
            )

    def to_dict(self) -> dict[str, Any]:
        """World-file keys: ``name``, ``objects``, ``reward`` (collect or avoid), ``gamma``,
        and ``companions`` and ``radius`` where they are not the defaults."""
        out: dict[str, Any] = {
            "name": self.name,
            "objects": self.objects,
            "reward": self.kind,
            "gamma": self.gamma,
        }
        if self.companions != "include":
            out["companions"] = self.companions
        if self.radius is not None:
            out["radius"] = float(self.radius)
        return out

    @property
    def consumes(self) -> bool:
        """Collected objects vanish."""
        return self.kind == "collect"

    def n_states(self, cfg: WorldConfig) -> int:
        """``(n_distance_bins + 1) × n_heading_bins`` (121 by default)."""
        return (cfg.n_distance_bins + 1) * cfg.n_heading_bins

    def terminal(self, cfg: WorldConfig) -> np.ndarray:
        """Contact states of a collect module (the object is gone), shape (S,) bool."""
        dist, _ = split_state(np.arange(self.n_states(cfg)), cfg)
        return (dist == 0) if self.consumes else np.zeros(self.n_states(cfg), bool)

    def observe(self, scene: Scene, cfg: WorldConfig) -> np.ndarray:
        """State of the nearest live object of :attr:`objects`, shape (B,)."""
        objects, alive = scene.kind(self.objects)
        if self.companions != "include":
            with_group = scene.companions(self.objects)
            alive = alive & (with_group if self.companions == "only" else ~with_group)
        d, b = nearest_object(scene.xy, scene.heading, objects, alive)
        if self.radius is not None:
            d = np.maximum(d - (self.radius - cfg.contact_radius), 0.0)
        return encode_object(d, b, cfg)

    def step(
        self, cont: np.ndarray, action: np.ndarray, cfg: WorldConfig
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Walker at the origin heading along +x, the object at (d cos θ, d sin θ)
        (configurations (distance, bearing), drawn by area in each state's bin)."""
        radial, angle, turn, step = self.motion(cont, action, cfg)
        obj = np.stack([radial * np.cos(angle), radial * np.sin(angle)], axis=-1)
        xy1, h1 = advance(np.zeros_like(obj), np.zeros_like(radial), turn, step)
        d1, b1 = relative_polar(xy1, h1, obj)
        contact = d1 < cfg.contact_radius
        reward = (contact if self.consumes else ~contact).astype(float)
        return np.stack([d1, b1], axis=-1), encode_object(d1, b1, cfg), reward


@dataclass(frozen=True)
class WalkwayModule(Module):
    """A module that follows the walkway: +1 for every step that ends on it.

    State: the signed distance ρ to the centre line (``n_walkway_bins`` log-compressed bins,
    positive on the left) times the walkway's direction relative to the heading
    (``n_heading_bins`` bins).

    Attributes
    ----------
    name
        Module name.
    gamma
        Discount factor.
    """

    name: str
    gamma: float = 0.9
    reward: ClassVar[str] = "stay-on"
    distance_edges = staticmethod(walkway_distance_edges)
    by_area: ClassVar[bool] = False

    @property
    def needs_walkway(self) -> bool:
        """It measures the walker against the walkway."""
        return True

    def to_dict(self) -> dict[str, Any]:
        """World-file keys: ``name``, ``reward = "stay-on"``, ``gamma``."""
        return {"name": self.name, "reward": self.reward, "gamma": self.gamma}

    def n_states(self, cfg: WorldConfig) -> int:
        """``n_walkway_bins × n_heading_bins`` (121 by default)."""
        return cfg.n_walkway_bins * cfg.n_heading_bins

    def observe(self, scene: Scene, cfg: WorldConfig) -> np.ndarray:
        """State from ρ and the walkway direction relative to each walker's heading."""
        rho, direction = scene.walkway_frame()
        return encode_walkway(rho, direction - scene.heading, cfg)

    def step(
        self, cont: np.ndarray, action: np.ndarray, cfg: WorldConfig
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Walker at (0, ρ) beside the line y = 0 running along +x, heading −ψ
        (configurations (ρ, ψ), drawn by length × angle in each state's bin)."""
        radial, angle, turn, step = self.motion(cont, action, cfg)
        xy = np.stack([np.zeros_like(radial), radial], axis=-1)
        xy1, h1 = advance(xy, -angle, turn, step)
        rho1, direction = _LINE.locate(xy1)
        psi1 = direction - h1
        reward = (np.abs(rho1) <= cfg.walkway_width / 2).astype(float)
        nxt = np.stack([rho1, (psi1 + np.pi) % (2 * np.pi) - np.pi], axis=-1)
        return nxt, encode_walkway(rho1, psi1, cfg), reward


#: World-file ``reward`` key → factory of keyword arguments (``name``, ``gamma``, ``objects``
#: and any further keys of the ``[[modules]]`` table).
MODULE_TYPES: dict[str, Callable[..., Module]] = {
    "collect": lambda **kw: ObjectModule(kind="collect", **kw),
    "avoid": lambda **kw: ObjectModule(kind="avoid", **kw),
    "stay-on": lambda **kw: WalkwayModule(**kw),
}


def register_module(reward: str, factory: Callable[..., Module]) -> None:
    """Make a module type available to world files as ``reward = "<reward>"``.

    Parameters
    ----------
    reward
        The key a ``[[modules]]`` table names it by.
    factory
        Called with the table's keys as keyword arguments (``name``, ``gamma``, ``objects``
        when given, and any keys of the module's own); returns a :class:`Module`. Its
        :meth:`~Module.to_dict` must return those keys again (with ``reward``), so a cached
        table and a written world file name it.
    """
    if not reward or not isinstance(reward, str):
        raise InputError(f"a module type needs a non-empty reward key, got {reward!r}")
    MODULE_TYPES[reward] = factory


def module_from_dict(d: Mapping[str, Any], where: str = "modules") -> Module:
    """Build a module from world-file keys (the inverse of :meth:`Module.to_dict`).

    Raises
    ------
    InputError
        Naming ``where`` and the key, for an unknown ``reward`` or keys the type refuses.
    """
    d = dict(d)
    reward = d.pop("reward", None)
    if reward not in MODULE_TYPES:
        raise InputError(
            f"{where}: reward {reward!r} is not a known module type "
            f"(expected one of {', '.join(sorted(MODULE_TYPES))})"
        )
    try:
        return MODULE_TYPES[reward](**d)
    except InputError as e:
        raise InputError(f"{where}: {e}") from None
    except TypeError as e:
        text = str(e)
        unknown = re.search(r"unexpected keyword argument '(\w+)'", text)
        missing = re.findall(r"'(\w+)'", text) if "missing" in text else []
        if unknown:
            text = f"unknown key modules.{unknown[1]} for reward {reward!r}"
        elif missing:
            text = f"reward {reward!r} needs key{'s' if len(missing) > 1 else ''} " + ", ".join(
                f"modules.{k}" for k in missing
            )
        raise InputError(f"{where}: {text}") from None


#: The default world's modules, in the order used everywhere.
DEFAULT_MODULES: tuple[Module, ...] = (
    ObjectModule("target", objects="target", kind="collect"),
    ObjectModule("obstacle", objects="obstacle", kind="avoid"),
    WalkwayModule("walkway"),
)
