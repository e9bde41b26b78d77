"""Registry of suites, policies and experts.

Two ways in, one lookup: a decorator (``@register_policy("dp")``) fills the table when a module is
imported, and Python entry points (groups ``harness.suites``, ``harness.policies``,
``harness.experts``) name the module to import. Built-ins are declared in this project's
``pyproject.toml`` through the same entry points, so an outside package adds a baseline exactly as
we do, with no edit here. Modules are imported only when their entry is looked up, so heavy
dependencies (torch, simulators) load only when used.
"""

from __future__ import annotations

from collections.abc import Callable
from importlib.metadata import EntryPoint, entry_points
from typing import Any, TypeVar

from harness.errors import HarnessError

KINDS = ("suites", "policies", "experts")
_SINGULAR = {"suites": "suite", "policies": "policy", "experts": "expert"}

_registered: dict[str, dict[str, Any]] = {kind: {} for kind in KINDS}

T = TypeVar("T")


def register(kind: str, name: str) -> Callable[[T], T]:
    if kind not in KINDS:
        raise ValueError(f"unknown registry kind {kind!r}; expected one of {KINDS}")

    def decorator(obj: T) -> T:
        previous = _registered[kind].get(name)
        if previous is not None and previous is not obj:
            raise HarnessError(f"{_SINGULAR[kind]} {name!r} is registered twice ({previous} and {obj})")
        _registered[kind][name] = obj
        obj.registry_name = name  # type: ignore[attr-defined]
        return obj

    return decorator


def register_suite(name: str) -> Callable[[T], T]:
    return register("suites", name)


def register_policy(name: str) -> Callable[[T], T]:
    return register("policies", name)


def register_expert(name: str) -> Callable[[T], T]:
    return register("experts", name)


def _entry_points(kind: str) -> dict[str, EntryPoint]:
    return {ep.name: ep for ep in entry_points(group=f"harness.{kind}")}


def names(kind: str) -> list[str]:
    """Every name of this kind, registered or discoverable, without importing anything."""
    return sorted(set(_registered[kind]) | set(_entry_points(kind)))


def get(kind: str, name: str) -> Any:
    """The registered object; imports its module on first use."""
    if name in _registered[kind]:
        return _registered[kind][name]
    eps = _entry_points(kind)
    if name not in eps:
        known = ", ".join(names(kind)) or "none"
        raise HarnessError(f"unknown {_SINGULAR[kind]} {name!r}; known: {known}")
    try:
        obj = eps[name].load()
    except ImportError as exc:
        raise HarnessError(f"{_SINGULAR[kind]} {name!r} cannot be loaded ({exc}); install its dependencies, "
                           "e.g. pip install -e '.[torch]'") from exc
    # An entry point may name a module (whose decorators register it) or the object itself.
    return _registered[kind].setdefault(name, obj)


def entry_point_source(kind: str, name: str) -> str:
    """Where an entry comes from: its distribution, for `harness list` to show outside packages."""
    ep = _entry_points(kind).get(name)
    if ep is None or ep.dist is None:
        return "local"
    return ep.dist.name
