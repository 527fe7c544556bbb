"""Typed, validated stage configuration loaded from `params.yaml`.

Every stage declares its section of `params.yaml` as a dataclass and loads it with
`load_section`. A misspelt key, a wrong type or an out-of-range value (the dataclass's own
`__post_init__` check) stops the stage *before any work*, with a message naming the key:

    params.yaml: generate_demos.episodes_critcal: unknown key (did you mean episodes_critical?)

Nested dataclass fields map onto YAML sub-sections (e.g. `teleop:` onto
`rlt.envs.teleop.TeleopConfig`); a sub-section only needs the keys it overrides.
"""

from __future__ import annotations

import dataclasses
import difflib
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

import yaml

T = TypeVar("T")


class ConfigError(ValueError):
    """A params file does not match its stage's config dataclass.

    `problems` lists every problem found (one message each, naming its key); str(error) is
    them joined by newlines, so one run of a check shows every typo, not only the first."""

    def __init__(self, *problems: str):
        self.problems = [m for p in problems for m in str(p).splitlines()] or ["invalid config"]
        super().__init__("\n".join(self.problems))


def load_section(path: str | Path = "params.yaml", section: str = "", cls: type[T] | None = None,
                 overrides: dict[str, Any] | None = None) -> T:
    """Load `section` of the YAML file at `path` into an instance of the dataclass `cls`.

    `overrides` (dotted keys relative to the section, e.g. {"teleop.noise_std": 0.1}) are
    applied on top, for tests and interactive use. Raises `ConfigError` naming the file and
    the dotted key on any unknown key, wrong type or invalid value.
    """
    if cls is None or not dataclasses.is_dataclass(cls):
        raise TypeError("load_section needs a dataclass type as cls")
    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text()) or {}
    except FileNotFoundError:
        raise ConfigError(f"{path}: file not found") from None
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: invalid YAML: {e}") from None
    if not isinstance(doc, dict):
        raise ConfigError(f"{path}: top level must be a mapping, got {type(doc).__name__}")
    if section:
        if section not in doc:
            raise ConfigError(f"{path}: missing section {section!r}{_suggest(section, doc)}")
        raw = doc[section]
    else:
        raw = doc
    raw = {} if raw is None else raw
    if overrides:
        raw = _apply_overrides(raw, overrides)
    return from_dict(cls, raw, where=f"{path}: {section}" if section else f"{path}:")


def from_dict(cls: type[T], raw: Any, where: str = "config") -> T:
    """Build dataclass `cls` from a mapping, recursively, checking keys and types.

    `where` prefixes error messages (e.g. "params.yaml: generate_demos").
    """
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: expected a mapping for {cls.__name__}, got {type(raw).__name__} {raw!r}")
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    hints = typing.get_type_hints(cls)
    kwargs, problems = {}, []
    # Every key is checked before raising: a user fixing params.yaml sees all problems at once.
    for key, value in raw.items():
        name = _join(where, str(key))
        if key not in fields:
            problems.append(f"{name}: unknown key{_suggest(str(key), fields)}")
            continue
        try:
            kwargs[key] = _convert(hints[key], value, name)
        except ConfigError as e:
            problems += e.problems
    problems += [f"{_join(where, n)}: required key is missing" for n, f in fields.items()
                 if n not in raw and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
    if problems:
        raise ConfigError(*problems)
    try:
        return cls(**kwargs)
    except (ValueError, TypeError) as e:
        # The dataclass's own __post_init__ validation; its message names the field.
        raise ConfigError(f"{where}: {e}") from None


def to_dict(obj: Any) -> Any:
    """A dataclass (possibly nested) as plain YAML/JSON-friendly values."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items()}
    return obj


# --- internals -----------------------------------------------------------------------------


def _join(where: str, key: str) -> str:
    """'params.yaml: demos' + 'x' -> 'params.yaml: demos.x'; 'params.yaml:' + 'x' -> 'params.yaml: x'."""
    return f"{where} {key}" if where.endswith(":") else f"{where}.{key}"


def _suggest(key: str, known) -> str:
    close = difflib.get_close_matches(key, list(known), n=1, cutoff=0.6)
    return f" (did you mean {close[0]}?)" if close else f" (known keys: {', '.join(sorted(map(str, known)))})"


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def _convert(tp: Any, value: Any, name: str) -> Any:
    """Check `value` against the annotation `tp`; return it converted (lists -> tuples etc.)."""
    if tp is Any:
        return value
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _convert(arg, value, name)
            except ConfigError:
                pass
        raise ConfigError(f"{name}: expected {_type_name(tp)}, got {type(value).__name__} {value!r}")
    if origin is typing.Literal:
        if value not in args:
            raise ConfigError(f"{name}: must be one of {list(args)}, got {value!r}")
        return value
    if dataclasses.is_dataclass(tp):
        return from_dict(tp, {} if value is None else value, where=name)
    if origin in (list, tuple) or tp in (list, tuple):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{name}: expected a list, got {type(value).__name__} {value!r}")
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(args) != len(value):
                raise ConfigError(f"{name}: expected {len(args)} items, got {len(value)}")
            items = [_convert(a, v, f"{name}[{i}]") for i, (a, v) in enumerate(zip(args, value))]
        else:
            item_tp = args[0] if args else Any
            items = [_convert(item_tp, v, f"{name}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if (origin is tuple or tp is tuple) else items
    if origin is dict or tp is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{name}: expected a mapping, got {type(value).__name__} {value!r}")
        kt, vt = args if args else (Any, Any)
        return {_convert(kt, k, f"{name}.{k}"): _convert(vt, v, f"{name}.{k}") for k, v in value.items()}
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{name}: expected bool (true/false), got {type(value).__name__} {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{name}: expected int, got {type(value).__name__} {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{name}: expected float, got {type(value).__name__} {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{name}: expected str, got {type(value).__name__} {value!r}")
        return value
    if isinstance(tp, type):
        if not isinstance(value, tp):
            raise ConfigError(f"{name}: expected {tp.__name__}, got {type(value).__name__} {value!r}")
        return value
    raise ConfigError(f"{name}: unsupported annotation {tp!r} in config dataclass")


def _apply_overrides(raw: dict, overrides: dict[str, Any]) -> dict:
    import copy

    out = copy.deepcopy(raw)
    for dotted, value in overrides.items():
        node = out
        *parents, leaf = dotted.split(".")
        for p in parents:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ConfigError(f"override {dotted}: {p} is not a section")
        node[leaf] = value
    return out


def check_ints(obj: Any, minimum: int, *keys: str) -> None:
    """Each named field of dataclass `obj` must be an int (not a bool) >= minimum; the error
    names the class and the field, e.g. `PLDConfig.eval_every must be an int >= 1, got 0`."""
    for k in keys:
        v = getattr(obj, k)
        if not isinstance(v, int) or isinstance(v, bool) or v < minimum:
            raise ValueError(f"{type(obj).__name__}.{k} must be an int >= {minimum}, got {v!r}")
