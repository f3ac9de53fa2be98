"""World files: a world, its modules and its layout sampler as TOML.

Read with the standard library's :mod:`tomllib`; :func:`world_toml` writes one back, with
comments, so that ``bayes-modirl world --out world.toml`` gives a user a working file to start
from. Keys (omitted keys take the default world's values)::

    step_length = 0.133            # metres per model step
    turns_deg = [-30, -15, 0, 15, 30]
    speeds = [0, 0.7, 1.4]         # optional: m/s as part of the action, with
    step_seconds = 0.4             # the duration of a model step (both or neither)
    heading_limit_deg = 50
    n_heading_bins = 11
    n_distance_bins = 10
    n_walkway_bins = 11
    contact_radius = 0.2
    [walkway]
    width = 1.5
    length = 50.0
    [layout]
    spread = 2.5
    counts = { target = 20, obstacle = 20 }
    [transitions]                  # the Monte Carlo estimate of the module MDPs
    samples = 2000
    max_distance = 10.0
    seed = 0
    [[modules]]
    name = "target"
    objects = "target"
    reward = "collect"
    gamma = 0.9

Every problem (an unknown key, a value of the wrong type, a module without a known
``reward``, two modules with one name, a layout kind no module looks at) is one
:class:`~bayes_modirl.errors.InputError` naming the file and the key.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from bayes_modirl.errors import InputError
from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.modules import MODULE_TYPES, module_from_dict

__all__ = ["parse_world", "read_world", "world_toml"]

#: Top-level key → (WorldConfig field, type).
_TOP: dict[str, tuple[str, type]] = {
    "step_length": ("step_length", float),
    "turns_deg": ("turns_deg", list),
    "speeds": ("speeds", list),
    "step_seconds": ("step_seconds", float),
    "heading_limit_deg": ("heading_limit_deg", float),
    "n_heading_bins": ("n_heading_bins", int),
    "n_distance_bins": ("n_distance_bins", int),
    "n_walkway_bins": ("n_walkway_bins", int),
    "contact_radius": ("contact_radius", float),
}
_TABLES: dict[str, dict[str, tuple[str, type]]] = {
    "walkway": {"width": ("walkway_width", float), "length": ("walkway_length", float)},
    "layout": {"spread": ("object_spread", float), "counts": ("object_counts", dict)},
    "transitions": {
        "samples": ("mc_samples", int),
        "max_distance": ("mc_max_distance", float),
        "seed": ("mc_seed", int),
    },
}


def _value(where: str, key: str, value: Any, kind: type) -> Any:
    """Check one value's type; numbers may be written as integers."""
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise InputError(f"{where}: {key} must be a number, got {value!r}")
        if not math.isfinite(value):
            raise InputError(f"{where}: {key} must be finite, got {value!r}")
        return float(value)
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise InputError(f"{where}: {key} must be a whole number, got {value!r}")
        return value
    if kind is list:
        if not isinstance(value, list) or not all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in value
        ):
            raise InputError(f"{where}: {key} must be a list of numbers, got {value!r}")
        return tuple(float(v) for v in value)
    if not isinstance(value, dict):
        raise InputError(f"{where}: {key} must be a table such as {{ target = 20 }}, got {value!r}")
    for k, v in value.items():
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise InputError(f"{where}: {key}.{k} must be a whole number ≥ 0, got {v!r}")
    return tuple(value.items())


def parse_world(data: Mapping[str, Any], where: str = "world") -> WorldConfig:
    """Build a :class:`WorldConfig` from a parsed world file.

    Parameters
    ----------
    data
        The TOML document as a dictionary.
    where
        Name used in messages (the file).

    Returns
    -------
    WorldConfig
    """
    fields: dict[str, Any] = {}
    for key, value in data.items():
        if key in _TOP:
            name, kind = _TOP[key]
            fields[name] = _value(where, key, value, kind)
        elif key in _TABLES:
            if not isinstance(value, dict):
                raise InputError(f"{where}: [{key}] must be a table")
            for sub, v in value.items():
                if sub not in _TABLES[key]:
                    raise InputError(
                        f"{where}: unknown key {key}.{sub} "
                        f"(expected {', '.join(key + '.' + k for k in _TABLES[key])})"
                    )
                name, kind = _TABLES[key][sub]
                fields[name] = _value(where, f"{key}.{sub}", v, kind)
        elif key != "modules":
            known = [*_TOP, *(f"[{t}]" for t in _TABLES), "[[modules]]"]
            raise InputError(f"{where}: unknown key {key!r} (expected {', '.join(known)})")
    if "modules" in data:
        tables = data["modules"]
        if not isinstance(tables, list) or not tables:
            raise InputError(f"{where}: modules must be one or more [[modules]] tables")
        modules = []
        names: set[str] = set()
        for i, table in enumerate(tables):
            at = f"{where}: modules[{i}]"
            if not isinstance(table, dict):
                raise InputError(f"{at} must be a [[modules]] table")
            name = table.get("name")
            if not isinstance(name, str) or not name:
                raise InputError(f"{at}.name must be given as text")
            at = f"{where}: module {name!r}"
            if name in names:
                raise InputError(f"{at}: two modules are named {name!r} (key modules.name)")
            names.add(name)
            if "reward" not in table:
                raise InputError(
                    f"{at} has no reward key (expected one of {', '.join(sorted(MODULE_TYPES))})"
                )
            if "gamma" in table:
                table = {**table, "gamma": _value(at, "gamma", table["gamma"], float)}
            if "objects" in table and not isinstance(table["objects"], str):
                raise InputError(f"{at}: objects must be a layout kind (text)")
            modules.append(module_from_dict(table, at))
        fields["modules"] = tuple(modules)
    try:
        return WorldConfig(**fields)
    except InputError as e:
        raise InputError(f"{where}: {e}") from None


def read_world(path: Path | str) -> WorldConfig:
    """Read a world file (TOML).

    Raises
    ------
    InputError
        For a missing or unreadable file, invalid TOML, or any invalid key (naming it).
    """
    path = Path(path)
    try:
        text = path.read_bytes()
    except OSError as e:
        raise InputError(f"{path}: cannot read the world file ({e.strerror or e})") from None
    try:
        data = tomllib.loads(text.decode("utf-8"))
    except UnicodeDecodeError:
        raise InputError(f"{path}: not UTF-8 text") from None
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"{path}: not a valid TOML file ({e})") from None
    return parse_world(data, str(path))


def _toml(value: Any) -> str:
    """A TOML literal of a number, text, list or flat table."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{ " + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items()) + " }"
    raise TypeError(f"cannot write {value!r} to a world file")


def _number(x: float) -> str:
    """A float written without a needless ``.0`` where it is whole (``-30`` not ``-30.0``)."""
    return str(int(x)) if float(x).is_integer() else repr(float(x))


_REWARD_NOTES = {
    "collect": "collect: +1 on contact, the object then vanishes",
    "avoid": "avoid: +1 per step not ending in contact",
    "stay-on": "stay-on: +1 per step ending on the walkway (no objects)",
}


def world_toml(cfg: WorldConfig | None = None, *, comments: bool = True) -> str:
    """A world file (TOML text) for a configuration; :func:`read_world` reads it back equal.

    Parameters
    ----------
    cfg
        The configuration (default: the default world).
    comments
        Explain every key (what ``bayes-modirl world`` writes).

    Returns
    -------
    str
    """
    cfg = cfg or WorldConfig()

    def line(key: str, value: str, note: str) -> str:
        return f"{key} = {value}" + (f"  # {note}" if comments and note else "")

    out = []
    if comments:
        out += [
            "# bayes_modirl world file: the walker's actions, the state encoders, the layout",
            "# sampler of `simulate`, and the modules. Omitted keys take the default world's",
            "# values. Use it with --world on qtables, simulate, encode, fit, plot, predict.",
            "",
        ]
    turns = "[" + ", ".join(_number(t) for t in cfg.turns_deg) + "]"
    out += [
        line("step_length", _toml(cfg.step_length), "metres per model step"),
        line("turns_deg", turns, "heading change of each action, degrees, + = left"),
        *(
            [
                line(
                    "speeds",
                    "[" + ", ".join(_number(v) for v in cfg.speeds) + "]",
                    "m/s: each moving speed with every turn; 0 is one action, stop",
                ),
                line("step_seconds", _toml(cfg.step_seconds), "seconds per model step"),
            ]
            if cfg.speeds
            else []
        ),
        line("heading_limit_deg", _number(cfg.heading_limit_deg), "bearings beyond ± clip"),
        line("n_heading_bins", str(cfg.n_heading_bins), "linear bearing bins"),
        line("n_distance_bins", str(cfg.n_distance_bins), "object distance bins (+1 contact)"),
        line("n_walkway_bins", str(cfg.n_walkway_bins), "signed walkway-distance bins"),
        line("contact_radius", _toml(cfg.contact_radius), "metres: contact with an object"),
        "",
        "[walkway]" + ("  # a layout's walkway comes from its 'path' rows" if comments else ""),
        line("width", _toml(cfg.walkway_width), "metres"),
        line("length", _toml(cfg.walkway_length), "the simulator's straight default walkway"),
        "",
        "[layout]" + ("  # what `simulate` samples per trial" if comments else ""),
        line("spread", _toml(cfg.object_spread), "objects within ± this of the centre line"),
        line("counts", _toml(dict(cfg.object_counts)), "objects per layout kind"),
        "",
        "[transitions]" + ("  # Monte Carlo estimate of the module MDPs" if comments else ""),
        line("samples", str(cfg.mc_samples), "continuous configurations per state"),
        line("max_distance", _toml(cfg.mc_max_distance), "metres: the farthest bin's edge"),
        line("seed", str(cfg.mc_seed), ""),
    ]
    for m in cfg.modules:
        d = m.to_dict()
        out += ["", "[[modules]]"]
        for key, value in d.items():
            note = ""
            if key == "objects":
                note = "the layout.csv kind this module looks at"
            elif key == "reward":
                note = _REWARD_NOTES.get(str(value), "")
            elif key == "gamma":
                note = "discount factor"
            out.append(line(key, _toml(value), note))
    return "\n".join(out) + "\n"
