"""The one check that turns a plain mapping (YAML, JSON, --option flags) into a typed dataclass:
unknown and missing keys are named, each value is checked against its field's type, and the
dataclass's own range checks (`__post_init__`, raising ValueError) are reported with where the
values came from, before anything is built."""

from __future__ import annotations

import dataclasses
import math
import re
from typing import Any, TypeVar

import yaml

from harness.errors import HarnessError

T = TypeVar("T")

# Names that become path components of a run directory: no separators, no `..`, no hidden files.
SAFE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]{0,127}$")


# Values a YAML document (a budget, a suite, an option) may expand to. Aliases are shared, not copied,
# by the loader, so nine nested levels of nine aliases each load at once as 9**9 values, which the
# first walk over them (a hash, a type check) would never finish.
MAX_YAML_VALUES = 100_000


def load_yaml(text: str, where: str) -> Any:
    """yaml.safe_load, refused with one HarnessError naming `where` when aliases expand it past
    MAX_YAML_VALUES values or make it contain itself (yaml.YAMLError is the caller's to word)."""
    value = yaml.safe_load(text)
    sizes: dict[int, int] = {}
    open_: set[int] = set()

    def size(node: Any) -> int:
        if not isinstance(node, (dict, list)):
            return 1
        if id(node) in sizes:
            return sizes[id(node)]
        if id(node) in open_:
            raise HarnessError(f"{where}: a YAML alias makes the document contain itself")
        open_.add(id(node))
        children = [*node.keys(), *node.values()] if isinstance(node, dict) else node
        sizes[id(node)] = total = 1 + sum(size(child) for child in children)
        open_.discard(id(node))
        if total > MAX_YAML_VALUES:
            raise HarnessError(f"{where}: the YAML expands to more than {MAX_YAML_VALUES:,} values (aliases "
                               "of aliases); write it out, or use fewer aliases")
        return total

    try:
        size(value)
    except RecursionError:
        raise HarnessError(f"{where}: the YAML is nested too deeply") from None
    return value


def check_path_name(value: str, what: str) -> str:
    if not isinstance(value, str) or not SAFE_NAME.match(value) or ".." in value:
        raise HarnessError(f"{what} {value!r} cannot name a folder: use letters, digits and _ . + - "
                           "(no path separators or '..')")
    return value


def check_keys(cls: type, values: dict[str, Any], where: str) -> None:
    if not isinstance(values, dict):
        raise HarnessError(f"{where}: expected a mapping, got {type(values).__name__}")
    fields = dataclasses.fields(cls)
    names = [f.name for f in fields]
    unknown = sorted(set(values) - set(names))
    if unknown:
        known = f"known: {', '.join(names)}" if names else "it takes none"
        raise HarnessError(f"{where}: unknown key(s) {', '.join(map(str, unknown))}; {known}")
    missing = sorted(f.name for f in fields if f.name not in values and f.default is dataclasses.MISSING
                     and f.default_factory is dataclasses.MISSING)
    if missing:
        raise HarnessError(f"{where}: missing key(s) {', '.join(missing)}")
    for f in fields:
        if f.name in values:
            problem = type_problem(values[f.name], str(f.type))
            if problem:
                raise HarnessError(f"{where}: {f.name} {problem}")


def from_mapping(cls: type[T], values: dict[str, Any], where: str) -> T:
    """`cls(**values)` after `check_keys`; (nested) lists become tuples, as frozen configs hold them."""
    check_keys(cls, values, where)
    try:
        return cls(**{key: _tuples(value) for key, value in values.items()})
    except (TypeError, ValueError) as exc:
        raise HarnessError(f"{where}: {exc}") from exc


_SCALARS = {"int": int, "float": (int, float), "bool": bool, "str": str}


def type_problem(value: Any, annotation: str) -> str | None:
    """Why `value` does not fit a field annotation such as `int`, `float | None`, `tuple[int, ...]`
    or `tuple[float, float]`; None when it fits (or the annotation is not one of these forms)."""
    options = _split(annotation, "|")
    if any(option == "None" for option in options) and value is None:
        return None
    reasons = []
    for option in (o for o in options if o != "None"):
        reason = _problem_one(value, option)
        if reason is None:
            return None
        reasons.append(reason)
    return reasons[0] if reasons else None


def _problem_one(value: Any, annotation: str) -> str | None:
    base, _, inner = annotation.partition("[")
    base = base.strip()
    if base in _SCALARS:
        expected = _SCALARS[base]
        if isinstance(value, bool) and base != "bool":
            return f"should be {base}, got {value!r}"
        if not isinstance(value, expected):
            return f"should be {base}, got {type(value).__name__} {value!r}"
        # YAML's .nan and .inf and JSON's NaN are floats that pass every `<` and `>` range check.
        return None if base != "float" or math.isfinite(value) else f"should be a finite number, got {value!r}"
    if base == "tuple" and inner:
        if not isinstance(value, (list, tuple)):
            return f"should be a list, got {type(value).__name__} {value!r}"
        parts = _split(inner.removesuffix("]"), ",")
        element_types = [parts[0]] * len(value) if parts[-1] == "..." else parts
        if parts[-1] != "..." and len(value) != len(parts):
            return f"should have {len(parts)} entries, got {len(value)}"
        for element, element_type in zip(value, element_types, strict=True):
            reason = _problem_one(element, element_type)
            if reason:
                return f"entries {reason}"
        return None
    if base in ("dict", "list", "tuple"):
        kinds = {"dict": dict, "list": (list, tuple), "tuple": (list, tuple)}
        return None if isinstance(value, kinds[base]) else f"should be a {base}, got {type(value).__name__}"
    return None  # other annotations (classes, Any) are the dataclass's own business


def _split(text: str, separator: str) -> list[str]:
    """Split at top-level separators (not inside brackets)."""
    parts, depth, current = [], 0, ""
    for char in text:
        depth += char == "["
        depth -= char == "]"
        if char == separator and depth == 0:
            parts.append(current.strip())
            current = ""
        else:
            current += char
    parts.append(current.strip())
    return [p for p in parts if p]


def _tuples(value: Any) -> Any:
    return tuple(_tuples(v) for v in value) if isinstance(value, (list, tuple)) else value

