"""A config checked against its schema: unknown keys, missing keys and types, each error naming the key.

:func:`check_schema` checks a plain mapping against one of :mod:`.schema`'s dataclasses with OmegaConf
(``OmegaConf.merge(OmegaConf.structured(schema), mapping)``): unknown keys,
missing keys (all but the optional ones) and types. OmegaConf converts what it can (``'5'`` to ``5``, ``1`` to ``True``,
``5`` to ``'5'``; it does not look inside a typed list's nested containers), so
the values it accepts are then held to their declared type exactly, with one
allowance: an integer where a float is expected. ``bool`` is not an integer.
Its errors become one-line :class:`~dogsheep_marl.errors.ConfigError` naming
the dotted key, the value and what is allowed.

:func:`check_values` then holds each value to its schema's rule (:func:`.schema_rules.rules`: the
ranges and choices, written beside the keys); what relates keys to each other is
:mod:`.config`'s (and :mod:`.selfplay_config`'s) to check.
"""

from __future__ import annotations

import dataclasses
import functools
import re
import typing
from collections.abc import Mapping

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import ConfigKeyError, OmegaConfBaseException

from ..errors import ConfigError
from .schema import keys
from .schema_rules import rules


def _describe(hint) -> str:
    """What a type hint allows, in the words of an error message."""
    args = typing.get_args(hint)
    if typing.get_origin(hint) is typing.Union:  # Optional[X]
        return _describe(next(a for a in args if a is not type(None))) + " or null"
    if typing.get_origin(hint) is list:
        return {int: "a list of integers", float: "a list of floats", str: "a list of strings"}.get(
            args[0], f"a list of {args[0]}")
    if dataclasses.is_dataclass(hint):
        return "a mapping"
    return {bool: "true or false", int: "an integer", float: "a float", str: "a string"}.get(hint, str(hint))


def _field_hint(schema, key: str):
    """The type of ``schema``'s field ``key`` (``None`` if it has none); for an
    instance, a field set to a schema instance has that schema's type."""
    if not isinstance(schema, type) and dataclasses.is_dataclass(getattr(schema, key, None)):
        return type(getattr(schema, key))
    return _type_hints(schema if isinstance(schema, type) else type(schema)).get(key)


@functools.cache
def _type_hints(schema: type) -> dict:
    return typing.get_type_hints(schema)


def _fits(value, hint) -> bool:
    """Whether ``value`` has the type ``hint`` exactly (an int is a float, a bool is not an int)."""
    if typing.get_origin(hint) is typing.Union:
        return any(_fits(value, a) for a in typing.get_args(hint))
    if hint is type(None):
        return value is None
    if typing.get_origin(hint) is list:
        return isinstance(value, list) and all(_fits(v, typing.get_args(hint)[0]) for v in value)
    if dataclasses.is_dataclass(hint):
        return isinstance(value, Mapping)
    if hint is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    return isinstance(value, hint)


def _misfit(value: Mapping, schema, prefix: str):
    """The first key of ``value`` (under ``schema``) whose value does not fit its
    type exactly: ``(dotted key, value, hint)``, or ``None``."""
    for key, v in value.items():
        hint = _field_hint(schema, key)
        if hint is None:
            continue
        if not _fits(v, hint):
            return f"{prefix}{key}", v, hint
        if dataclasses.is_dataclass(hint):
            found = _misfit(v, hint, f"{prefix}{key}.")
            if found:
                return found
    return None


def _lookup(value, schema, path: list):
    """The value and schema node at ``path`` (keys and list indices), or ``None``."""
    node, hint = value, schema
    for step in path:
        if isinstance(step, int):
            if typing.get_origin(hint) is not list or not isinstance(node, list) or step >= len(node):
                return None
            node, hint = node[step], typing.get_args(hint)[0]
        else:
            if not isinstance(node, Mapping) or step not in node:
                return None
            next_hint = _field_hint(hint, step) if dataclasses.is_dataclass(hint) else None
            if next_hint is None:
                return None
            node, hint = node[step], next_hint
    return node, hint


def _path(full_key: str) -> list:
    """``'model.hidden[1]'`` -> ``['model', 'hidden', 1]``."""
    return [int(p) if p.isdigit() else p for p in re.findall(r"[^.\[\]]+", full_key or "")]


def _type_error(where: str, key: str, value, hint):
    raise ConfigError(f"invalid config {where}{key}={value!r}: must be {_describe(hint)}")


def _absent(value: Mapping, schema, prefix: str = ""):
    """The dotted keys of ``schema``'s fields that must be given and ``value`` lacks."""
    for f in dataclasses.fields(schema):
        hint = _field_hint(schema, f.name)
        if f.name not in value:
            if not f.metadata.get("optional"):
                yield prefix + f.name
        elif dataclasses.is_dataclass(hint) and isinstance(value[f.name], Mapping):
            yield from _absent(value[f.name], hint, f"{prefix}{f.name}.")


def check_schema(value: Mapping, schema, where: str = "") -> None:
    """Check ``value`` (a mapping of plain values) against ``schema`` (a schema dataclass or
    an instance of one); ``where`` is its dotted key (``''`` for a whole run,
    ``'selfplay'`` for a section), which prefixes the keys in the messages.
    Raises :class:`ConfigError` for an unknown or missing key or a value of
    the wrong type; returns nothing (the caller keeps ``value`` as it is)."""
    prefix = f"{where}." if where else ""
    if isinstance(value, DictConfig):
        value = OmegaConf.to_container(value, resolve=True)
    if not isinstance(value, Mapping):
        raise ConfigError(f"invalid config {where}={value!r}: must be a mapping")
    try:
        merged = OmegaConf.merge(OmegaConf.structured(schema), value)
    except ConfigKeyError as err:  # an unknown key: name every unknown key of its mapping
        path = _path(err.full_key)
        found = _lookup(value, schema, path[:-1])
        if found and isinstance(found[0], Mapping) and dataclasses.is_dataclass(found[1]):
            mapping, section = found
            allowed = keys(section)
            parent = "".join(f"{p}." for p in path[:-1])
            unknown = sorted(str(k) for k in set(mapping) - set(allowed))
            raise ConfigError(f"unknown config key(s) {[prefix + parent + k for k in unknown]}; "
                              f"allowed: {sorted(allowed)}") from None
        raise ConfigError(f"unknown config key {prefix}{err.full_key}") from None
    except OmegaConfBaseException as err:  # a value of the wrong type
        path = _path(err.full_key)
        # Name the list itself, not one of its items: the key as it is written.
        while path and isinstance(path[-1], int):
            path.pop()
        found = _lookup(value, schema, path) if path else None
        if found:
            _type_error(prefix, ".".join(path), *found)
        misfit = _misfit(value, schema, "")
        if misfit:
            _type_error(prefix, *misfit)
        raise ConfigError(f"invalid config {where or 'value'}: {str(err).splitlines()[0]}") from None
    missing = set(OmegaConf.missing_keys(merged)) | set(_absent(value, schema))
    if missing:
        raise ConfigError(f"missing config key(s) {sorted(prefix + k for k in missing)}")
    misfit = _misfit(value, schema, "")  # what OmegaConf accepted by converting it
    if misfit:
        _type_error(prefix, *misfit)


def check_values(section: Mapping, schema, where: str = "") -> None:
    """Each value of ``section`` (checked by :func:`check_schema`) held to its rule in ``schema``
    (:func:`.schema_rules.rules`; ``null``, where the schema allows it, has none); the first that
    breaks its rule raises a :class:`ConfigError` naming the key (``where``: the section's
    dotted key, ``""`` at the top level), the value and what is allowed."""
    for key, rule in rules(schema).items():
        value = section.get(key)
        if value is not None and (problem := rule.problem(value, section)):
            raise ConfigError(f"invalid config {where + '.' if where else ''}{key}={value!r}: {problem}")
