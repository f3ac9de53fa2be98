"""World configuration: every number that defines the world, its modules and their MDPs.

A :class:`WorldConfig` is frozen and hashable; its :meth:`~WorldConfig.key` (a hash of all
fields, the modules included, plus :data:`MODEL_VERSION`) names the cached unit Q-tables, so a
changed configuration never reads a stale cache. A world file (TOML) is read into one by
:func:`~bayes_modirl.world.worldfile.read_world`.

The flow is one way: configuration → modules (:mod:`~bayes_modirl.world.modules`) → module
MDPs (:mod:`~bayes_modirl.world.mdp`) → unit Q-tables (:mod:`~bayes_modirl.world.qtables`) →
features.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bayes_modirl.world.modules import DEFAULT_MODULES, Module, module_from_dict

#: Module names of the default world, in the order used everywhere (arrays, CSV columns,
#: weight vectors).
MODULES: tuple[str, ...] = tuple(m.name for m in DEFAULT_MODULES)

#: Bumped whenever the meaning of a configuration changes (encoders, MDP construction), so
#: that Q-tables cached by an older version are never read.
MODEL_VERSION = 2

#: Objects of each kind per sampled layout, unless a configuration says otherwise.
DEFAULT_COUNT = 20


@dataclass(frozen=True)
class WorldConfig:
    """Parameters of a world (DESIGN.md §3), its modules and their MDPs.

    The defaults are the default world: three modules (``target``: collect, ``obstacle``:
    avoid, ``walkway``: stay on), a straight walkway, 20 targets and 20 obstacles per layout.

    Attributes
    ----------
    turns_deg
        Heading changes of the actions, in degrees, positive = turn left (counter-clockwise).
        Action ``a`` turns by ``turns_deg[a]`` and then steps ``step_length`` forward.
    step_length
        Distance walked per step, metres (0.133 m: 300 steps ≈ 40 m, the paper's trajectory).
    speeds
        Walking speeds (m/s) as part of the action, in increasing order, or empty (the
        default: one speed, every step ``step_length`` long and recordings resampled by arc
        length). With speeds a model step lasts ``step_seconds``: each moving speed has every
        turn (walk ``speed × step_seconds`` after turning), and a speed of 0 is one action,
        ``stop`` (the walker stays where it is and keeps its heading). Actions are ordered by
        speed, then turn (:attr:`action_turns_rad`, :attr:`action_steps`,
        :attr:`action_labels`).
    step_seconds
        Duration (s) of one model step; needed with ``speeds``, and only with them.
    n_distance_bins
        ``|S_d|`` of the object modules: distance bins outside contact (10; +1 contact = 11).
    n_walkway_bins
        ``|S_d|`` of the walkway module's signed-distance bins (11).
    n_heading_bins
        Linear heading bins over ``±heading_limit_deg`` (11).
    heading_limit_deg
        Headings beyond ±this are clipped into the edge bins (50°).
    contact_radius
        Distance to an object's centre below which the walker is in contact (0.2 m).
    walkway_width
        Width of the walkway, metres; the walkway module is rewarded while ``|ρ| ≤ width/2``.
    walkway_length
        Length of the simulator's default straight walkway along +x, metres.
    object_spread
        Sampled objects are scattered uniformly within ``±object_spread`` metres of the
        centre line.
    object_counts
        Objects per sampled layout, as ``(kind, count)`` pairs in sampling order; a mapping
        is accepted. Default: :data:`DEFAULT_COUNT` of every kind the modules look at.
    mc_samples
        Monte Carlo samples per state used to estimate each module's transition model.
    mc_max_distance
        Outer radius (m) of the farthest distance bin when sampling continuous states.
    mc_seed
        Seed of the Monte Carlo transition estimate (part of the cache key).
    modules
        The modules (:class:`~bayes_modirl.world.modules.Module`), in the order used
        everywhere; world-file dictionaries are accepted too.
    """

    turns_deg: tuple[float, ...] = (-30.0, -15.0, 0.0, 15.0, 30.0)
    step_length: float = 0.133
    speeds: tuple[float, ...] = ()
    step_seconds: float | None = None
    n_distance_bins: int = 10
    n_walkway_bins: int = 11
    n_heading_bins: int = 11
    heading_limit_deg: float = 50.0
    contact_radius: float = 0.2
    walkway_width: float = 1.5
    walkway_length: float = 50.0
    object_spread: float = 2.5
    object_counts: tuple[tuple[str, int], ...] | None = None
    mc_samples: int = 2000
    mc_max_distance: float = 10.0
    mc_seed: int = 0
    modules: tuple[Module, ...] = field(default=DEFAULT_MODULES)

    def __post_init__(self) -> None:
        # Normalise sequences to tuples so that equal configurations hash equally.
        object.__setattr__(self, "turns_deg", tuple(float(t) for t in self.turns_deg))
        object.__setattr__(self, "speeds", tuple(float(v) for v in self.speeds))
        if self.step_seconds is not None:
            object.__setattr__(self, "step_seconds", float(self.step_seconds))
        modules = tuple(
            m if isinstance(m, Module) else module_from_dict(m, f"modules[{i}]")
            for i, m in enumerate(self.modules)
        )
        object.__setattr__(self, "modules", modules)
        counts = self.object_counts
        if counts is None:
            kinds = dict.fromkeys(m.objects for m in modules if m.objects is not None)
            counts = [(k, DEFAULT_COUNT) for k in kinds]
        elif isinstance(counts, Mapping):
            counts = counts.items()
        object.__setattr__(self, "object_counts", tuple((str(k), int(n)) for k, n in counts))
        problems = []
        names = [m.name for m in modules]
        if not modules:
            problems.append("at least one module is needed")
        for name in names:
            if not isinstance(name, str) or not name or any(c in name for c in ",= \t\n"):
                problems.append(
                    f"module name {name!r} must be non-empty text without , = or spaces"
                )
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            problems.append(f"two modules are named {dup[0]!r}")
        if any(not 0.0 <= float(m.gamma) < 1.0 for m in modules):
            problems.append("gamma values must lie in [0, 1)")
        if len(self.turns_deg) < 2:
            problems.append("at least two actions (turns_deg) are needed")
        problems += self._speed_problems()
        for name in ("step_length", "contact_radius", "walkway_width", "walkway_length"):
            if not getattr(self, name) > 0:
                problems.append(f"{name} must be positive")
        for name in ("n_distance_bins", "n_walkway_bins", "n_heading_bins", "mc_samples"):
            if int(getattr(self, name)) < 1:
                problems.append(f"{name} must be at least 1")
        if any(n < 0 for _, n in self.object_counts):
            problems.append("object counts must be non-negative")
        seen = {m.objects for m in modules if m.objects is not None}
        unseen = [k for k, _ in self.object_counts if k not in seen]
        if unseen:
            problems.append(f"layout.counts names kind {unseen[0]!r}, which no module looks at")
        if problems:
            from bayes_modirl.errors import InputError

            raise InputError("invalid world configuration: " + "; ".join(problems))

    def _speed_problems(self) -> list[str]:
        """What is wrong with ``speeds`` and ``step_seconds``, in words."""
        v = np.asarray(self.speeds)
        if not len(v):
            return (
                []
                if self.step_seconds is None
                else [
                    "step_seconds is the duration of a model step with speeds; without speeds the "
                    "steps are by arc length (step_length)"
                ]
            )
        problems = []
        if len(v) < 2:
            problems.append("speeds needs at least two speeds (one speed: leave it out)")
        if not (np.all(np.isfinite(v)) and np.all(v >= 0) and np.all(np.diff(v) > 0)):
            problems.append(
                f"speeds must be finite, non-negative and increasing (m/s), got {list(self.speeds)}"
            )
        if self.step_seconds is None or not self.step_seconds > 0:
            problems.append("speeds need step_seconds, the duration (s) of one model step, > 0")
        return problems

    # ----------------------------------------------------------------------------------
    @property
    def module_names(self) -> tuple[str, ...]:
        """Module names, in order."""
        return tuple(m.name for m in self.modules)

    @property
    def gamma(self) -> tuple[float, ...]:
        """Discount factor of each module, in module order."""
        return tuple(float(m.gamma) for m in self.modules)

    @property
    def object_kinds(self) -> tuple[str, ...]:
        """Layout kinds the modules look at, in module order, each once."""
        return tuple(dict.fromkeys(m.objects for m in self.modules if m.objects is not None))

    @property
    def consumed_kinds(self) -> tuple[str, ...]:
        """Layout kinds whose objects vanish once touched (looked at by a consuming module)."""
        return tuple(dict.fromkeys(m.objects for m in self.modules if m.consumes))

    def reach(self, kind: str) -> float:
        """Distance (m) within which an object of ``kind`` is touched: the largest
        ``radius`` of the modules that look at it, else ``contact_radius``."""
        radii = [
            r
            for m in self.modules
            if m.objects == kind and (r := getattr(m, "radius", None)) is not None
        ]
        return float(max(radii)) if radii else float(self.contact_radius)

    @property
    def needs_walkway(self) -> bool:
        """Whether some module measures the walker against the walkway."""
        return any(m.needs_walkway for m in self.modules)

    def module(self, name: str) -> Module:
        """The module called ``name``."""
        for m in self.modules:
            if m.name == name:
                return m
        from bayes_modirl.errors import InputError

        raise InputError(f"no module {name!r} (modules: {', '.join(self.module_names)})")

    @property
    def n_actions(self) -> int:
        """Number of actions ``A``: the turns, times the moving speeds, plus ``stop`` where
        a speed is 0."""
        return len(self.action_turns_rad)

    @property
    def turns_rad(self) -> np.ndarray:
        """Each turn of the action set in radians, shape (n_turns,) (the actions' own turns,
        with speeds: :attr:`action_turns_rad`)."""
        return np.deg2rad(np.asarray(self.turns_deg))

    def _per_action(self, moving: Callable[[float], Any], stop: Any) -> np.ndarray:
        """``moving(speed)`` (n_turns values) for each moving speed and ``stop`` for a speed
        of 0, in action order, shape (A,): the one place that orders the actions."""
        return np.concatenate([[stop] if v == 0 else moving(v) for v in self.speeds])

    @property
    def action_turns_rad(self) -> np.ndarray:
        """Heading change of each action in radians, shape (A,) (0 for ``stop``)."""
        if not self.speeds:
            return self.turns_rad
        return self._per_action(lambda v: self.turns_rad, 0.0)

    @property
    def action_steps(self) -> np.ndarray:
        """Distance (m) each action walks after its turn, shape (A,): ``step_length``, or
        with speeds ``speed × step_seconds`` (0 for ``stop``)."""
        if not self.speeds:
            return np.full(len(self.turns_deg), float(self.step_length))
        step = float(self.step_seconds or 0.0)
        return self._per_action(lambda v: np.full(len(self.turns_deg), v * step), 0.0)

    @property
    def action_speeds(self) -> np.ndarray | None:
        """The speed (m/s) of each action, shape (A,), or ``None`` without speeds."""
        if not self.speeds:
            return None
        return self._per_action(lambda v: np.full(len(self.turns_deg), v), 0.0)

    @property
    def action_labels(self) -> tuple[str, ...]:
        """Each action in words: ``turn -30°``, or with speeds ``-30° at 0.7 m/s`` and
        ``stop``."""
        if not self.speeds:
            return tuple(f"turn {t:+g}°" for t in self.turns_deg)
        turns = self.turns_deg
        labels = self._per_action(lambda v: [f"{t:+g}° at {v:g} m/s" for t in turns], "stop")
        return tuple(str(label) for label in labels)

    @property
    def module_states(self) -> tuple[int, ...]:
        """Number of states of each module, in module order."""
        return tuple(int(m.n_states(self)) for m in self.modules)

    @property
    def n_states(self) -> int:
        """States per module when every module has the same number (121 by default)."""
        sizes = set(self.module_states)
        if len(sizes) != 1:
            from bayes_modirl.errors import InputError

            raise InputError(
                "the modules have different numbers of states "
                f"({dict(zip(self.module_names, self.module_states, strict=True))}); "
                "use module_states"
            )
        return sizes.pop()

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable dictionary of all fields (modules as world-file dictionaries)."""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d["turns_deg"] = list(self.turns_deg)
        if self.speeds:
            d["speeds"] = list(self.speeds)
        else:  # a world without speeds: the same dictionary and key as before they existed
            del d["speeds"], d["step_seconds"]
        d["object_counts"] = [list(kc) for kc in self.object_counts]  # ordered, as sampled
        d["modules"] = [m.to_dict() for m in self.modules]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> WorldConfig:
        """Inverse of :meth:`to_dict`; unknown keys raise an error."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            from bayes_modirl.errors import InputError

            raise InputError(f"unknown world configuration keys: {sorted(unknown)}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})

    def key(self) -> str:
        """Short hash of the configuration and :data:`MODEL_VERSION` (cache file name)."""
        payload = json.dumps({"v": MODEL_VERSION, **self.to_dict()}, sort_keys=True)
        return hashlib.sha256(payload.encode()).hexdigest()[:16]

    def replace(self, **changes: Any) -> WorldConfig:
        """A copy with some fields changed."""
        return dataclasses.replace(self, **changes)

    def with_gamma(self, gamma: float | tuple[float, ...] | Mapping[str, float]) -> WorldConfig:
        """A copy whose modules have other discount factors.

        Parameters
        ----------
        gamma
            One value for all modules, one per module in order, or ``{name: value}`` for
            some modules.
        """
        if isinstance(gamma, Mapping):
            for name in gamma:
                self.module(name)
            values = [float(gamma.get(m.name, m.gamma)) for m in self.modules]
        elif np.ndim(gamma) == 0:
            values = [float(gamma)] * len(self.modules)  # type: ignore[arg-type]
        else:
            values = [float(g) for g in gamma]  # type: ignore[union-attr]
            if len(values) != len(self.modules):
                from bayes_modirl.errors import InputError

                raise InputError(f"gamma needs one value per module ({len(self.modules)})")
        modules = tuple(
            dataclasses.replace(m, gamma=g)  # type: ignore[type-var]
            for m, g in zip(self.modules, values, strict=True)
        )
        return self.replace(modules=modules)

    def with_counts(self, **counts: int) -> WorldConfig:
        """A copy with other numbers of objects per sampled layout, e.g. ``target=5``."""
        merged = dict(self.object_counts) | {k: int(v) for k, v in counts.items()}
        return self.replace(object_counts=tuple(merged.items()))
