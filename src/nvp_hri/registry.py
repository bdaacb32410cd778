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
    """``cls(**given, **[stage.options])`` of a cell file; an option the class does not take (one
    of ``errors``) is a ConfigError naming ``file: stage.options``."""
    try:
        return cls(**given, **cell_file.options.get(stage, {}))
    except errors as exc:
        raise ConfigError(f"{cell_file.source}: {stage}.options: {exc}") from None
