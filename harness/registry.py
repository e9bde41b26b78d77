"""Registry of suites, policies and experts: Python entry points, one registration path.

Groups ``harness.suites``, ``harness.policies`` and ``harness.experts`` name the object to load.
Built-ins are declared in this project's ``pyproject.toml`` through the same groups, so an outside
package adds a baseline exactly as we do, with no edit here. An entry is imported only when it is
looked up, so heavy dependencies (torch, simulators) load only when used.
"""

from __future__ import annotations

from importlib.metadata import EntryPoint, entry_points
from typing import Any

from harness.errors import HarnessError

KINDS = ("suites", "policies", "experts")
_SINGULAR = {"suites": "suite", "policies": "policy", "experts": "expert"}

_loaded: dict[str, dict[str, Any]] = {kind: {} for kind in KINDS}


def _entry_points(kind: str) -> dict[str, EntryPoint]:
    if kind not in KINDS:
        raise ValueError(f"unknown registry kind {kind!r}; expected one of {KINDS}")
    return {ep.name: ep for ep in entry_points(group=f"harness.{kind}")}


def names(kind: str) -> list[str]:
    """Every name of this kind, without importing anything."""
    return sorted(_entry_points(kind))


def get(kind: str, name: str) -> Any:
    """The registered object; imports its module on first use."""
    if name in _loaded[kind]:
        return _loaded[kind][name]
    eps = _entry_points(kind)
    if name not in eps:
        known = ", ".join(sorted(eps)) or "none"
        raise HarnessError(f"unknown {_SINGULAR[kind]} {name!r}; known: {known}")
    try:
        obj = eps[name].load()
    except ImportError as exc:
        raise HarnessError(f"{_SINGULAR[kind]} {name!r} cannot be loaded ({exc}); install its dependencies, "
                           "e.g. pip install -e '.[torch]'") from exc
    return _loaded[kind].setdefault(name, obj)


def entry_point_source(kind: str, name: str) -> str:
    """Where an entry comes from: its distribution, for `harness list` to show outside packages."""
    ep = _entry_points(kind).get(name)
    if ep is None or ep.dist is None:
        return "local"
    return ep.dist.name


def module_of(kind: str, name: str) -> str | None:
    """The module an entry lives in, without importing it (None for an unknown name)."""
    ep = _entry_points(kind).get(name)
    return ep.module if ep is not None else None
