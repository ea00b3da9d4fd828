"""Strict experiment configs: YAML → nested dataclasses; an unknown key is an error naming the valid ones.

A config has the sections ``domain`` (what to mesh), ``map`` (the start map), ``measure``,
``optimize``, an experiment-specific ``params`` section (schema from the experiment module),
and ``sweep`` (dotted key → list of values; one run point per combination).
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import itertools
import math
import os
import types
import typing
from pathlib import Path

import yaml

from .._errors import ConfigError, VoldistError
from ..optim import OptimizeOptions

DOMAIN_KINDS = ("wave", "cube", "surface", "tets")
#: ``domain.mesher`` → the meshers tried, in order, for a surface meshed keeping its topology.
MESHERS = {"auto": ("pytetwild", "tetgen"), "pytetwild": ("pytetwild",), "tetgen": ("tetgen",)}  # tried in order
#: The values of ``map.kind`` (:class:`MapConfig`).
MAP_KINDS = ("ball", "cylinder", "cube-ball", "cube-cylinder", "identity")


def is_number(v) -> bool:
    """A finite int or float (not a bool).

    **Arguments:**

    - `v`: any value read from a config.

    **Returns:** `True` for a finite `int` or `float` that is not a `bool`.

    >>> is_number(1.5), is_number(float("inf")), is_number(True)
    (True, False, False)
    """
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def is_int(v) -> bool:
    """An int (not a bool).

    **Arguments:**

    - `v`: any value read from a config.

    **Returns:** `True` for an `int` that is not a `bool`.
    """
    return isinstance(v, int) and not isinstance(v, bool)


_num = is_number


def need(ok: bool, key: str, must: str, value) -> None:
    """Raise ``ConfigError('key: must be ..., got value')`` unless ``ok`` (the sections' checks).

    **Arguments:**

    - `ok`: the check's outcome; nothing happens when it is true.
    - `key`: the config key checked, named first in the message.
    - `must`: what the value must be, in words (`"finite and > 0"`).
    - `value`: the value found, shown with `repr`.

    **Returns:** None.

    **Raises:** :class:`~voldist_jax.ConfigError` when `ok` is false.
    """
    if not ok:
        raise ConfigError(f"{key}: must be {must}, got {value!r}")


def one_of(value, key: str, choices) -> None:
    """Raise ``ConfigError('key: must be one of [...], got value')`` unless ``value`` is one of ``choices``.

    **Arguments:**

    - `value`: the value found.
    - `key`: the config key checked, named first in the message.
    - `choices`: the allowed values (any container; listed in the message in its order).

    **Returns:** None.

    **Raises:** :class:`~voldist_jax.ConfigError` when `value` is not in `choices`.
    """
    need(value in choices, key, f"one of {list(choices)}", value)


@dataclasses.dataclass
class DomainConfig:
    """The ``domain`` section of a config: the source mesh to build (see :func:`make_domain`).

    Every field is checked on construction; a bad value raises :class:`~voldist_jax.ConfigError`.

    **Fields:**

    - `kind`: ``wave`` (Eq. 25/29, pytetwild), ``cube`` (N³ hexes), ``surface`` (a closed surface file,
      repaired and tetrahedralized keeping its topology) or ``tets`` (a tet mesh file).
    - `amplitude`, `frequency`: ``wave``: lists of numbers, one wave term per pair (as many of each).
    - `resolution`: ``wave``: the surface's subdivision level, in [0, 8].
    - `edge_length`: the target edge length of the tetrahedralization (``wave``, ``surface``), > 0.
    - `n`: ``cube``: cubes per side (N ≥ 1).
    - `split`: ``cube``: tets per cube, 5 or 6.
    - `path`: ``surface``/``tets``: the file to read; it may start with ``data:`` (the shared data folder).
    - `keep_topology`: ``surface``: repair the surface and keep its genus-0 topology (pytetwild, else TetGen).
    - `mesher`: with `keep_topology`: a key of :data:`MESHERS` (``auto``, ``pytetwild`` or ``tetgen``).
    """

    kind: str = "wave"
    amplitude: list = dataclasses.field(default_factory=lambda: [0.1])
    frequency: list = dataclasses.field(default_factory=lambda: [10.0])
    resolution: int = 5
    edge_length: float = 0.05
    n: int = 8
    split: int = 6
    path: str | None = None
    keep_topology: bool = True  # surface: repair it, keep its genus-0 topology (pytetwild, else TetGen)
    mesher: str = "auto"  # keep_topology: auto (pytetwild, else TetGen), pytetwild or tetgen

    def __post_init__(self):
        one_of(self.kind, "kind", DOMAIN_KINDS)
        need(
            isinstance(self.amplitude, list) and all(map(_num, self.amplitude)), "amplitude", "numbers", self.amplitude
        )
        need(
            isinstance(self.frequency, list) and all(map(_num, self.frequency)), "frequency", "numbers", self.frequency
        )
        if self.kind == "wave":
            need(len(self.amplitude) == len(self.frequency) > 0, "amplitude", "as many as frequency", self.amplitude)
        need(isinstance(self.resolution, int) and 0 <= self.resolution <= 8, "resolution", "in [0, 8]", self.resolution)
        need(_num(self.edge_length) and self.edge_length > 0, "edge_length", "finite and > 0", self.edge_length)
        need(isinstance(self.n, int) and self.n >= 1, "n", "an integer >= 1", self.n)
        one_of(self.split, "split", (5, 6))
        one_of(self.mesher, "mesher", tuple(MESHERS))
        ok = self.mesher == "auto" or (self.kind == "surface" and self.keep_topology)
        need(ok, "mesher", "auto unless kind is surface with keep_topology", self.mesher)
        if self.kind in ("surface", "tets"):
            need(isinstance(self.path, str) and self.path != "", "path", f"a file (domain.kind={self.kind})", self.path)


@dataclasses.dataclass
class MapConfig:
    """The ``map`` section of a config: the start map (see :func:`make_map`).

    Every field is checked on construction; a bad value raises :class:`~voldist_jax.ConfigError`.

    **Fields:**

    - `kind`: one of :data:`MAP_KINDS`: ``ball`` (Eq. 24), ``cylinder`` (Eq. 23), ``cube-ball``/``cube-cylinder``
      (Eq. 22), ``identity``.
    - `a`: ``ball``/``cylinder``: the radial exponent a of ``(r / ζ)^a``, > 0.
    - `center`: ``ball``/``cylinder``: ``origin``, ``bbox``, ``centroid`` or a point ``[x, y, z]``.
    - `radius`: ``ball``/``cylinder``: the target radius, > 0.
    - `axis`: ``cylinder``: ``x``, ``y`` or ``z``.
    """

    kind: str = "ball"
    a: float = 1.0
    center: typing.Any = "origin"
    radius: float = 1.0
    axis: str = "z"

    def __post_init__(self):
        one_of(self.kind, "kind", MAP_KINDS)
        need(_num(self.a) and self.a > 0, "a", "finite and > 0", self.a)
        need(_num(self.radius) and self.radius > 0, "radius", "finite and > 0", self.radius)
        one_of(self.axis, "axis", ("x", "y", "z"))
        c = self.center
        ok = c in ("origin", "bbox", "centroid") or (isinstance(c, list) and len(c) == 3 and all(map(_num, c)))
        need(ok, "center", "origin, bbox, centroid or [x, y, z]", c)


@dataclasses.dataclass
class MeasureConfig:
    weights: str = "volume"
    sigma: str = "exact"
    directions: int = 64

    def __post_init__(self):
        one_of(self.weights, "weights", ("volume", "uniform"))
        one_of(self.sigma, "sigma", ("exact", "sampled"))
        need(
            isinstance(self.directions, int) and self.directions >= 3, "directions", "an integer >= 3", self.directions
        )


@dataclasses.dataclass
class Config:
    name: str
    experiment: str
    description: str = ""
    seed: int = 0
    domain: DomainConfig = dataclasses.field(default_factory=DomainConfig)
    map: MapConfig = dataclasses.field(default_factory=MapConfig)
    measure: MeasureConfig = dataclasses.field(default_factory=MeasureConfig)
    optimize: OptimizeOptions = dataclasses.field(default_factory=OptimizeOptions)
    params: typing.Any = None
    sweep: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        n = self.name
        ok = isinstance(n, str) and n not in ("", ".", "..") and not any(ch in n for ch in "/\\\0:")
        need(ok, "name", "a plain folder name (no path separators, not . or ..)", n)


class _StrictLoader(yaml.SafeLoader):
    """YAML's safe loader, but a key given twice in one mapping is an error (PyYAML keeps the last)."""

    def construct_mapping(self, node, deep=False):
        seen: dict = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            if key in seen:
                raise ConfigError(
                    f"duplicate key {key!r} at line {key_node.start_mark.line + 1} (first at line {seen[key]})"
                )
            seen[key] = key_node.start_mark.line + 1
        return super().construct_mapping(node, deep=deep)


def safe_load(text: str, where: str):
    """Parse YAML text strictly; any syntax error or duplicate key is a :class:`ConfigError` naming ``where``."""
    try:
        return yaml.load(text, Loader=_StrictLoader)  # a SafeLoader subclass
    except ConfigError as e:
        raise ConfigError(f"{where}: {e}") from None
    except (yaml.YAMLError, ValueError, TypeError, RecursionError) as e:
        msg = " ".join(str(e).split())
        raise ConfigError(f"{where}: not valid YAML ({msg})") from None


def _unknown(key, valid, where):
    close = difflib.get_close_matches(key, valid, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return ConfigError(f"unknown key {where + str(key)!r}{hint}; valid keys: {', '.join(valid)}")


def _coerce(value, typ, where):
    origin = typing.get_origin(typ)
    if typ is typing.Any:
        return value
    if origin is typing.Union or origin is types.UnionType:  # Optional[X], X | None
        if value is None:
            return None
        (inner,) = [t for t in typing.get_args(typ) if t is not type(None)]
        return _coerce(value, inner, where)
    if typ is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true/false, got {value!r}")
        return value
    if typ is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if typ is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if typ is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    if typ is list or origin is list:
        if not isinstance(value, list):
            value = [value]
        return list(value)
    if typ is dict or origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a mapping, got {value!r}")
        return dict(value)
    if dataclasses.is_dataclass(typ):
        return build(typ, value, where + ".")
    return value


def build(cls, data, where: str = ""):
    """Build dataclass ``cls`` from a mapping, strictly (unknown keys and wrong types are errors)."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{where or 'config'}: expected a mapping, got {data!r}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    hints = typing.get_type_hints(cls)
    for k in data:
        if k not in fields:
            raise _unknown(k, list(fields), where)
    kwargs = {}
    for name, f in fields.items():
        if name in data:
            kwargs[name] = _coerce(data[name], hints[name], f"{where}{name}")
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(f"missing required key {where}{name!r}")
    return construct(cls, kwargs, where)


def construct(cls, kwargs: dict, where: str = ""):
    """``cls(**kwargs)``; any error of its checks (``__post_init__``) becomes a :class:`ConfigError` naming the key."""
    try:
        return cls(**kwargs)
    except (VoldistError, ValueError, TypeError) as e:  # the sections' own checks, and experiments' Params
        raise ConfigError(f"{where}{e}") from None


def parse_value(text: str):
    """A ``--set`` value: YAML scalar/list syntax (``0.5``, ``true``, ``[1, 2]``, ``lbfgs``)."""
    return safe_load(text, f"--set value {text!r}")


def apply_override(raw: dict, dotted: str, value):
    """Set ``raw['a']['b'] = value`` for ``dotted='a.b'`` (creating sections as needed)."""
    d = raw
    parts = dotted.split(".")
    for p in parts[:-1]:
        if d.get(p) is None:
            d[p] = {}
        if not isinstance(d[p], dict):
            raise ConfigError(f"--set {dotted}: {p!r} is not a section")
        d = d[p]
    d[parts[-1]] = value


def shipped_configs() -> dict[str, Path]:
    """The configs that ship with the package (``voldist_jax.configs``), by name: ``{"default": path, ...}``."""
    from importlib.resources import files

    folder = files("voldist_jax.configs")
    return {Path(str(f)).stem: Path(str(f)) for f in folder.iterdir() if str(f).endswith(".yaml")}


def find_config(path) -> Path:
    """A config file: ``path`` itself if it is a file, else the shipped config of that name (``default``,
    ``fig1``, ... with or without ``.yaml``); an error lists the shipped names."""
    p = Path(path)
    if p.is_file():
        return p
    shipped = shipped_configs()
    name = p.name.removesuffix(".yaml") if p.parent == Path(".") else None
    if name in shipped:
        return shipped[name]
    raise FileNotFoundError(f"config not found: {p} (neither a file nor a shipped config: {sorted(shipped)})")


def load_raw(path) -> dict:
    p = find_config(path)
    try:
        text = p.read_bytes().decode("utf-8")
    except UnicodeDecodeError:
        raise ConfigError(f"{p}: not a text (UTF-8) YAML file") from None
    if "\0" in text:
        raise ConfigError(f"{p}: not a text YAML file (it holds NUL bytes)")
    raw = safe_load(text, str(p)) or {}
    if not isinstance(raw, dict):
        raise ConfigError(f"{p}: the top level must be a mapping, got {type(raw).__name__}")
    return raw


def resolve(raw: dict, params_cls=None, overrides=()) -> Config:
    """Apply ``key=value`` overrides to a raw config and validate it (params with ``params_cls``)."""
    raw = copy.deepcopy(raw)
    for ov in overrides:
        if "=" not in ov:
            raise ConfigError(f"--set expects key=value, got {ov!r}")
        k, v = ov.split("=", 1)
        apply_override(raw, k.strip(), parse_value(v))
    cfg = build(Config, raw)
    if params_cls is not None:
        cfg.params = build(params_cls, raw.get("params"), "params.")
    elif raw.get("params"):
        raise ConfigError(f"experiment {cfg.experiment!r} takes no params section, got {list(raw['params'])}")
    for key, values in cfg.sweep.items():
        if not isinstance(values, list) or not values:
            raise ConfigError(f"sweep.{key}: expected a non-empty list of values, got {values!r}")
        section, _, leaf = key.partition(".")
        for value in values:
            test = copy.deepcopy(raw)
            test.pop("sweep", None)
            apply_override(test, key, value)
            build(Config, {k: v for k, v in test.items() if k != "params"} | {"params": None})
            if section == "params" and params_cls is not None:
                build(params_cls, test.get("params"), "params.")
    return cfg


def sweep_points(cfg: Config) -> list[dict]:
    """One ``{dotted key: value}`` dict per combination of the sweep values (``[{}]`` without a sweep)."""
    if not cfg.sweep:
        return [{}]
    keys = list(cfg.sweep)
    return [dict(zip(keys, combo)) for combo in itertools.product(*(cfg.sweep[k] for k in keys))]


def with_point(cfg: Config, point: dict) -> Config:
    """A copy of ``cfg`` with a sweep point's values set."""
    c = copy.deepcopy(cfg)
    for key, value in point.items():
        c = _replace_at(c, key.split("."), value)
    return c


def _replace_at(obj, parts: list, value, where: str = ""):
    """``obj`` with the dotted attribute ``parts`` set to ``value``; every section is rebuilt (and checked)."""
    if len(parts) == 1:
        return construct(type(obj), {**_fields(obj), parts[0]: value}, where)
    inner = _replace_at(getattr(obj, parts[0]), parts[1:], value, f"{where}{parts[0]}.")
    return construct(type(obj), {**_fields(obj), parts[0]: inner}, where)


def _fields(obj) -> dict:
    return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj) if f.init}


def to_dict(cfg: Config) -> dict:
    return dataclasses.asdict(cfg)


def data_dir() -> Path:
    """The shared data folder: ``$VOLDIST_DATA``, else ``../shared/data`` relative to the current directory."""
    env = os.environ.get("VOLDIST_DATA")
    return Path(env) if env else Path("..") / "shared" / "data"


def resolve_path(path: str) -> Path:
    """``data:REL`` → the shared data folder / REL (error naming where it looked); ``shipped:NAME`` → the
    package's own data file NAME (``shipped:ubend.obj``, a small non-star surface); else the path itself."""
    if path.startswith("shipped:"):
        from importlib.resources import files

        p = Path(str(files("voldist_jax").joinpath("data", path[8:])))
        if not p.is_file():
            names = sorted(Path(str(f)).name for f in files("voldist_jax").joinpath("data").iterdir())
            raise FileNotFoundError(f"{path}: no such file shipped with the package (shipped: {names})")
        return p
    if path.startswith("data:"):
        p = data_dir() / path[5:]
        if not p.exists():
            where = "$VOLDIST_DATA" if os.environ.get("VOLDIST_DATA") else "../shared/data (from the current directory)"
            raise FileNotFoundError(
                f"{path}: not found under {data_dir().resolve()} ({where}); set VOLDIST_DATA to the data folder"
            )
        return p
    return Path(path)
