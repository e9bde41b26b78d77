"""The layering of docs/architecture.md, checked on the source: no import runs back up the layers,
no import cycle between harness modules, policies never import the harness, experts never import
policies."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

# Lower layers first; a module may import its own layer or lower ones (sub-packages of one layer,
# train and evaluate, do not import each other).
LAYERS = [
    ("core", ["harness.errors", "harness.atomic", "harness.schema", "harness.provenance", "harness.seeding",
              "harness.gl", "harness.registry", "harness.locks", "harness.devices"]),
    ("config", ["harness.budgets"]),
    ("suites", ["harness.suites"]),
    ("data", ["harness.data"]),
    ("runs", ["harness.policy_factory", "harness.runs"]),
    ("train", ["harness.train"]),
    ("evaluate", ["harness.evaluate"]),
    ("report", ["harness.report"]),
    ("jobs", ["harness.jobs"]),
    ("cli", ["harness.cli", "harness.doctor", "harness"]),
]
SIBLINGS = {("train", "evaluate"), ("evaluate", "train")}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def layer_of(module: str) -> int:
    best = None
    for rank, (_, prefixes) in enumerate(LAYERS):
        for prefix in prefixes:
            if module == prefix or module.startswith(prefix + "."):
                if best is None or len(prefix) > best[1]:
                    best = (rank, len(prefix))
    assert best is not None, f"{module} is in no layer of docs/architecture.md"
    return best[0]


def imports(path: Path) -> set[str]:
    """Every module imported anywhere in the file (lazy imports inside functions included)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            # `from a.b import c` imports a.b.c when c is a module, else a.b (resolve_module decides).
            found.update(f"{node.module}.{alias.name}" for alias in node.names)
    return found


def sources(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


def resolve_module(name: str, known: set[str]) -> str | None:
    """`harness.report.paper` for `from harness.report import paper`; None for a non-module name."""
    while name and name not in known:
        name = name.rpartition(".")[0]
    return name or None


def upward_imports(name: str, imported: set[str], known: set[str]) -> list[str]:
    found = []
    for module in imported:
        target = resolve_module(module, known) if module.startswith("harness") else None
        if target is None or target == name:
            continue
        here, there = layer_of(name), layer_of(target)
        if there > here or (LAYERS[here][0], LAYERS[there][0]) in SIBLINGS:
            found.append(f"{name} ({LAYERS[here][0]}) imports {target} ({LAYERS[there][0]})")
    return found


def test_no_harness_import_runs_back_up_the_layers():
    modules = {module_name(p): p for p in sources("harness")}
    upward = [line for name, path in modules.items() for line in upward_imports(name, imports(path), set(modules))]
    assert not upward, "\n".join(upward)


def test_no_import_cycle_between_harness_modules():
    modules = {module_name(p): p for p in sources("harness")}
    graph = {name: {resolve_module(i, set(modules)) for i in imports(path) if i.startswith("harness")} - {None, name}
             for name, path in modules.items()}
    # Package __init__ files are imported by their children implicitly; cycles through them are not real.
    graph = {name: {t for t in targets if modules[t].name != "__init__.py"} for name, targets in graph.items()}
    state: dict[str, int] = {}

    def visit(node: str, trail: list[str]) -> None:
        state[node] = 1
        for target in graph[node]:
            if state.get(target) == 1:
                pytest.fail("import cycle: " + " -> ".join(trail[trail.index(target):] + [node, target])
                            if target in trail else f"import cycle through {node} -> {target}")
            if target not in state:
                visit(target, trail + [node])
        state[node] = 2

    for name in graph:
        if name not in state:
            visit(name, [])


@pytest.mark.parametrize(("package", "forbidden"), [("policies", "harness"), ("experts", "policies")])
def test_policies_never_import_the_harness_and_experts_never_import_policies(package, forbidden):
    offenders = [f"{path.relative_to(ROOT)}: {name}" for path in sources(package) for name in imports(path)
                 if name == forbidden or name.startswith(forbidden + ".")]
    assert not offenders, "\n".join(offenders)


def test_the_layer_check_flags_upward_and_sibling_imports():
    known = {module_name(p) for p in sources("harness")}
    assert upward_imports("harness.suites.metaworld", {"harness.report.tables.RowKey"}, known)
    assert upward_imports("harness.train.trainer", {"harness.evaluate.evaluator"}, known)
    assert not upward_imports("harness.report.write", {"harness.runs.finished_records", "numpy"}, known)
