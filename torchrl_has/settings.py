"""Checks of a settings dataclass: each field's type from its annotation, then its range.

Every failure is a :class:`ConfigError` that names the field, the value given and what was
expected, so a front end (the training recipe) can report it under its own key
(``optim.lr`` for :class:`~torchrl_has.agents.has.HASConfig`'s ``lr``) with :meth:`ConfigError.renamed`.
"""

from __future__ import annotations

import dataclasses
import re
import types
import typing
from collections.abc import Mapping


class ConfigError(ValueError):
    """A setting out of its type or range.

    Args:
        field: the setting's name (dotted for nested dataclasses: ``agent.lr``).
        value: the value given.
        expected: what it must be, as a phrase ("a number (float)", "in (0, 1]").
        related: other settings the phrase names (renamed with ``field``).
    """

    def __init__(self, field: str, value, expected: str, related: tuple[str, ...] = ()) -> None:
        self.field, self.value, self.expected, self.related = field, value, expected, tuple(related)
        super().__init__(f"{field} must be {expected}, got {value!r}")

    def within(self, prefix: str) -> ConfigError:
        """The same error for a field of a nested settings object called ``prefix``."""
        mapping = {r: f"{prefix}.{r}" for r in self.related}
        return ConfigError(f"{prefix}.{self.field}", self.value,
                           _substitute(self.expected, mapping), tuple(mapping.values()))

    def renamed(self, names: Mapping[str, str]) -> ConfigError:
        """The same error under a front end's names (fields it does not map keep theirs)."""
        mapping = {r: names.get(r, r) for r in self.related}
        return ConfigError(names.get(self.field, self.field), self.value,
                           _substitute(self.expected, mapping), tuple(mapping.values()))


def _substitute(text: str, mapping: Mapping[str, str]) -> str:
    """Replaces whole setting names only (``k`` is not the k of ``k_max``)."""
    for old in sorted(mapping, key=len, reverse=True):
        text = re.sub(rf"(?<![\w.]){re.escape(old)}(?!\w)", mapping[old], text)
    return text


def describe(hint) -> str:
    """The phrase for a type annotation: ``float | None`` -> "a number (float) or null"."""
    if hint is type(None):
        return "null"
    if hint is bool:
        return "true or false (bool)"
    if hint is int:
        return "an integer"
    if hint is float:
        return "a number (float)"
    if hint is str:
        return "a string"
    origin = typing.get_origin(hint)
    if origin is typing.Literal:
        return f"one of {typing.get_args(hint)!r}"
    if origin in (typing.Union, types.UnionType):
        return " or ".join(describe(a) for a in typing.get_args(hint))
    if origin in (tuple, list):
        args = typing.get_args(hint)
        return f"a list of {describe(args[0]).removeprefix('an ').removeprefix('a ')}s"
    return getattr(hint, "__name__", str(hint))


def matches(value, hint) -> bool:
    """Whether ``value`` has the annotated type (an int is a float; a bool is not an int)."""
    if hint is typing.Any:
        return True
    if hint is type(None):
        return value is None
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if hint is str:
        return isinstance(value, str)
    origin = typing.get_origin(hint)
    if origin is typing.Literal:
        # the type too: True is no choice of (-1, 1)
        return any(type(value) is type(a) and value == a for a in typing.get_args(hint))
    if origin in (typing.Union, types.UnionType):
        return any(matches(value, a) for a in typing.get_args(hint))
    if origin in (tuple, list):
        args = [a for a in typing.get_args(hint) if a is not Ellipsis]
        return isinstance(value, (tuple, list)) and all(matches(v, args[0]) for v in value)
    if isinstance(hint, type):
        return isinstance(value, hint)
    return True


def check_types(obj) -> None:
    """Raises a :class:`ConfigError` for the first field of dataclass ``obj`` whose value
    does not have its annotated type (nested settings dataclasses are checked too)."""
    hints = typing.get_type_hints(type(obj))
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            try:
                check_types(value)
            except ConfigError as err:
                raise err.within(f.name) from None
            continue
        hint = hints[f.name]
        if not matches(value, hint):
            raise ConfigError(f.name, value, describe(hint))


def settings_class(hint) -> type | None:
    """The settings dataclass an annotation holds (``SchedulerConfig | None`` -> ``SchedulerConfig``)."""
    if dataclasses.is_dataclass(hint):
        return hint
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        found = [a for a in typing.get_args(hint) if dataclasses.is_dataclass(a)]
        return found[0] if len(found) == 1 else None
    return None


def from_dict(cls, values: Mapping, *, unknown: str = "absent: it is not a setting", path: str = ""):
    """The settings dataclass ``cls`` from a nested mapping of its fields (a hydra config's
    container, a checkpoint's ``dataclasses.asdict``): nested settings from their mappings,
    lists as tuples (but for ``list`` fields); fields not given keep their defaults.
    Nothing is validated beyond the names.

    Raises:
        ConfigError: a key that names no field, by its dotted path, with ``unknown`` as
            what it must be.
    """
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls) if f.init}
    kwargs = {}
    for key, value in values.items():
        if key not in names:
            raise ConfigError(f"{path}{key}", value, unknown)
        nested = settings_class(hints[key])
        if nested is not None and isinstance(value, Mapping):
            value = from_dict(nested, value, unknown=unknown, path=f"{path}{key}.")
        elif isinstance(value, list) and typing.get_origin(hints[key]) is not list:
            value = tuple(value)
        kwargs[key] = value
    return cls(**kwargs)


def replace_settings(config, changes: Mapping[str, object]):
    """A copy of dataclass ``config`` with ``changes``, each named by its dotted path.

    Example:
        >>> from torchrl_has.agents.has import HASConfig
        >>> replace_settings(HASConfig(), {"scheduler.k": 5, "network.hidden": (16,)}).scheduler.k
        5
    """
    grouped: dict[str, dict] = {}
    for key, value in changes.items():
        head, _, rest = key.partition(".")
        grouped.setdefault(head, {})[rest] = value
    updates = {}
    names = {f.name for f in dataclasses.fields(config)}
    for head, items in grouped.items():
        if head not in names:
            raise ConfigError(head, items, f"a field of {type(config).__name__}")
        if "" in items:
            updates[head] = items.pop("")
        if items:
            section = updates.get(head, getattr(config, head))
            if section is None:  # a section the config does not hold yet: from its defaults
                section = settings_class(typing.get_type_hints(type(config))[head])()
            updates[head] = replace_settings(section, items)
    return dataclasses.replace(config, **updates)


def check_choice(name: str, value, allowed) -> None:
    if value not in allowed:
        raise ConfigError(name, value, f"one of {tuple(allowed)}")


def check_range(name: str, value, low=None, high=None, *, low_open=False, high_open=False) -> None:
    """``value`` within [low, high] (a bound None: unbounded; ``*_open``: excluded)."""
    ok = value == value  # NaN is in no range
    if low is not None:
        ok = ok and (value > low if low_open else value >= low)
    if high is not None:
        ok = ok and (value < high if high_open else value <= high)
    if not ok:
        if low is not None and high is not None:
            phrase = f"in {'(' if low_open else '['}{low}, {high}{')' if high_open else ']'}"
        elif low is not None:
            phrase = f"{'>' if low_open else '>='} {low}"
        else:
            phrase = f"{'<' if high_open else '<='} {high}"
        raise ConfigError(name, value, phrase)
