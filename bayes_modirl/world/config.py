"""World configuration: every number that defines the walkway world and its module MDPs.

A :class:`WorldConfig` is frozen and hashable; its :meth:`~WorldConfig.key` (a hash of all
fields plus :data:`MODEL_VERSION`) names the cached unit Q-tables, so a changed configuration
never reads a stale cache.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: Module names, in the order used everywhere (arrays, CSV columns, weight vectors).
MODULES: tuple[str, ...] = ("target", "obstacle", "walkway")

#: Bumped whenever the meaning of a configuration changes (encoders, MDP construction), so
#: that Q-tables cached by an older version are never read.
MODEL_VERSION = 1


@dataclass(frozen=True)
class WorldConfig:
    """Parameters of the default world (DESIGN.md §3) and of the module MDPs.

    Attributes
    ----------
    turns_deg
        Heading changes of the actions, in degrees, positive = turn left (counter-clockwise).
        Action ``a`` turns by ``turns_deg[a]`` and then steps ``step_length`` forward.
    step_length
        Distance walked per step, metres (0.133 m: 300 steps ≈ 40 m, the paper's trajectory).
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
        Length of the default straight walkway along +x, metres.
    object_spread
        Objects are scattered uniformly within ``±object_spread`` metres of the centre line.
    n_targets, n_obstacles
        Objects per sampled layout.
    gamma
        Discount factor of each module, in :data:`MODULES` order.
    mc_samples
        Monte Carlo samples per state used to estimate each module's transition model.
    mc_max_distance
        Outer radius (m) of the farthest distance bin when sampling continuous states.
    mc_seed
        Seed of the Monte Carlo transition estimate (part of the cache key).
    """

    turns_deg: tuple[float, ...] = (-30.0, -15.0, 0.0, 15.0, 30.0)
    step_length: float = 0.133
    n_distance_bins: int = 10
    n_walkway_bins: int = 11
    n_heading_bins: int = 11
    heading_limit_deg: float = 50.0
    contact_radius: float = 0.2
    walkway_width: float = 1.5
    walkway_length: float = 50.0
    object_spread: float = 2.5
    n_targets: int = 20
    n_obstacles: int = 20
    gamma: tuple[float, ...] = (0.9, 0.9, 0.9)
    mc_samples: int = 2000
    mc_max_distance: float = 10.0
    mc_seed: int = 0
    modules: tuple[str, ...] = field(default=MODULES)

    def __post_init__(self) -> None:
        # Normalise sequences to tuples of floats so that equal configurations hash equally.
        object.__setattr__(self, "turns_deg", tuple(float(t) for t in self.turns_deg))
        object.__setattr__(self, "gamma", tuple(float(g) for g in self.gamma))
        object.__setattr__(self, "modules", tuple(self.modules))
        problems = []
        if self.modules != MODULES:
            problems.append(f"modules must be {MODULES}, got {self.modules}")
        if len(self.gamma) != len(self.modules):
            problems.append(f"gamma needs one value per module ({len(self.modules)})")
        if any(not 0.0 <= g < 1.0 for g in self.gamma):
            problems.append("gamma values must lie in [0, 1)")
        if len(self.turns_deg) < 2:
            problems.append("at least two actions (turns_deg) are needed")
        for name in ("step_length", "contact_radius", "walkway_width", "walkway_length"):
            if not getattr(self, name) > 0:
                problems.append(f"{name} must be positive")
        for name in ("n_distance_bins", "n_walkway_bins", "n_heading_bins", "mc_samples"):
            if int(getattr(self, name)) < 1:
                problems.append(f"{name} must be at least 1")
        if self.n_targets < 0 or self.n_obstacles < 0:
            problems.append("n_targets and n_obstacles must be non-negative")
        if problems:
            from bayes_modirl.errors import InputError

            raise InputError("invalid world configuration: " + "; ".join(problems))

    # ----------------------------------------------------------------------------------
    @property
    def n_actions(self) -> int:
        """Number of actions ``A``."""
        return len(self.turns_deg)

    @property
    def turns_rad(self) -> np.ndarray:
        """Heading change of each action in radians, shape (A,)."""
        return np.deg2rad(np.asarray(self.turns_deg))

    @property
    def n_states(self) -> int:
        """States per module: (distance bins incl. contact) × heading bins = 121 by default."""
        n_object = (self.n_distance_bins + 1) * self.n_heading_bins
        n_walk = self.n_walkway_bins * self.n_heading_bins
        if n_object != n_walk:
            from bayes_modirl.errors import InputError

            raise InputError(
                "all modules must have the same number of states: "
                f"object modules have {n_object}, the walkway {n_walk}"
            )
        return n_object

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable dictionary of all fields."""
        d = dataclasses.asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}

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
