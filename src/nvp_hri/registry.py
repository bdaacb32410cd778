"""Backends are registered by name as "module:Class" strings and built in exactly one place, so a
heavy backend's module is imported only when that backend is asked for."""

from __future__ import annotations

import importlib

from .errors import ConfigError


def resolve_backend(registry: dict[str, str], kind: str, name: str):
    """Import and return the class registered as ``name``; an unknown name is a ConfigError listing the known."""
    target = registry.get(name) if isinstance(name, str) else None
    if target is None:
        raise ConfigError(f"unknown {kind} {name!r}; known: {', '.join(sorted(registry))}")
    module_name, _, class_name = target.partition(":")
    return getattr(importlib.import_module(module_name), class_name)


def build_backend(registry: dict[str, str], kind: str, name: str, *args, **kwargs):
    """Import and instantiate ``registry[name]``; an unknown name is a ConfigError listing the known."""
    return resolve_backend(registry, kind, name)(*args, **kwargs)


def build_from_options(cls, cell_file, stage: str, errors: tuple = (TypeError,), **given):
    """``cls(**given, **[stage.options])`` of a cell file, the options checked against what ``cls``
    takes (:func:`build_with_options`); a ConfigError names ``file: stage.options``. ``errors``:
    what else the constructor may raise for a bad option value."""
    where = f"{cell_file.source}: {stage}.options"
    try:
        return build_with_options(cls, cell_file.options.get(stage, {}), where, **given)
    except errors as exc:
        raise ConfigError(f"{where}: {exc}") from None


def build_with_options(cls, options, where: str, config_class=None, **given):
    """``cls(config, **given, **rest)`` from a cell file's ``[stage.options]`` table, checked first:
    keys that are fields of ``config_class`` (a dataclass, e.g. the segmenters' ``SegmenterConfig``)
    build ``config``; every other key must be a keyword ``cls`` takes. An unknown key, or a value of
    the wrong type, is a ConfigError naming ``where`` (e.g. ``cell.toml: segmenter.options``) and
    the known keys — before anything is built."""
    import dataclasses
    import inspect

    from .errors import NvpHriError

    if not isinstance(options, dict):
        raise ConfigError(f"{where}: expected a table of options, got {options!r}")
    fields = {f.name: f for f in dataclasses.fields(config_class)} if config_class is not None else {}
    params = inspect.signature(cls).parameters
    open_ended = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
    taken = {n for n, p in params.items() if p.kind in (inspect.Parameter.POSITIONAL_OR_KEYWORD,
                                                        inspect.Parameter.KEYWORD_ONLY)} - {"config", *given}
    unknown = sorted(k for k in options if k not in fields and k not in taken)
    if unknown and not open_ended:
        raise ConfigError(f"{where}: unknown option(s) {unknown}; known: {', '.join(sorted({*fields, *taken}))}")
    config_kw, rest = {}, {}
    for key, value in options.items():
        if key in fields:
            default = fields[key].default
            config_kw[key] = tuple(value) if isinstance(default, tuple) and isinstance(value, list) else value
        else:
            rest[key] = value
    try:
        if config_class is not None:
            given["config"] = config_class(**config_kw)
        return cls(**given, **rest)
    except NvpHriError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: {exc}") from None


def refuse_options(cell_file, stage: str, backend: str) -> None:
    """For a backend that takes no ``[stage.options]``: a ConfigError if the cell file gives any
    (an option that would be ignored is a mistake the user should hear about)."""
    given = cell_file.options.get(stage, {})
    if given:
        raise ConfigError(f"{cell_file.source}: {stage}.options: {backend} takes no options here "
                          f"(got {', '.join(sorted(given))})")
