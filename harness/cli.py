"""The `harness` command line. Every user-facing failure is one `error:` line and a non-zero exit."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from harness import registry
from harness.errors import HarnessError


def _suite(name: str):
    return registry.get("suites", name)()


def _image_size(text: str | None) -> tuple[int, int] | None:
    if text is None:
        return None
    try:
        height, width = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise HarnessError(f"--image-size must look like 128x128 (height x width), got {text!r}") from None
    if height < 8 or width < 8:
        raise HarnessError(f"--image-size must be at least 8x8, got {text!r}")
    return height, width


def cmd_list(args: argparse.Namespace) -> int:
    listing: dict[str, object] = {"suites": {}, "policies": {}, "experts": {}}
    for name in registry.names("suites"):
        suite = _suite(name)
        listing["suites"][name] = {"groups": suite.config.groups, "paper_groups": suite.config.paper_groups,
                                   "source": registry.entry_point_source("suites", name)}
    for kind in ("policies", "experts"):
        for name in registry.names(kind):
            entry = registry.get(kind, name)
            doc = (entry.__doc__ or "").strip().splitlines()
            listing[kind][name] = {"source": registry.entry_point_source(kind, name),
                                   "description": doc[0] if doc else ""}
    if args.json:
        print(json.dumps(listing, indent=2))
        return 0
    print("suites:")
    for name, info in listing["suites"].items():
        print(f"  {name}  (from {info['source']})")
        for group, tasks in info["groups"].items():
            tag = " [paper]" if group in info["paper_groups"] else ""
            print(f"    {group}{tag} ({len(tasks)}): {', '.join(tasks)}")
    for kind in ("policies", "experts"):
        print(f"{kind}:")
        if not listing[kind]:
            print("  (none)")
        for name, info in listing[kind].items():
            print(f"  {name:22s} {info['description']}  (from {info['source']})")
    return 0


def cmd_doctor(args: argparse.Namespace) -> int:
    from harness.doctor import run_doctor

    return run_doctor()


def cmd_collect(args: argparse.Namespace) -> int:
    from harness.collect import collect

    suite = _suite(args.suite)
    result = collect(suite, args.task, args.episodes, args.seed, Path(args.out), expert_name=args.expert,
                     overwrite=args.overwrite, image_size=_image_size(args.image_size), camera=args.camera,
                     progress=not args.quiet)
    print(f"wrote {result.out}: {result.stats.successes} demos, {result.frames} frames in "
          f"{result.seconds:.1f} s ({result.frames / result.seconds:.1f} frames/s)")
    print(result.summary_line())
    return 0


def cmd_expert_success(args: argparse.Namespace) -> int:
    from harness.expert_table import write_expert_table

    suite = _suite(args.suite)
    write_expert_table(suite, suite.resolve_tasks(args.tasks), args.episodes, args.seed, Path(args.out))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="harness", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("list", help="suites (tasks, groups), policies and experts")
    p.add_argument("--json", action="store_true", help="print as JSON")
    p.set_defaults(func=cmd_list)

    p = sub.add_parser("doctor", help="check the simulators and the headless GL backend")
    p.set_defaults(func=cmd_doctor)

    p = sub.add_parser("collect", help="collect expert demonstrations into a zarr demo store")
    p.add_argument("--suite", required=True)
    p.add_argument("--task", required=True)
    p.add_argument("--episodes", type=int, default=50, help="successful demos to keep (paper: 50)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="output directory (a .zarr store)")
    p.add_argument("--expert", help="expert name (default: the suite's)")
    p.add_argument("--image-size", help="HxW, e.g. 84x84 (default: the suite's)")
    p.add_argument("--camera", help="camera name (default: the suite's)")
    p.add_argument("--overwrite", action="store_true", help="replace a non-empty --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_collect)

    p = sub.add_parser("expert-success", help="expert success rates (no rendering) beside the paper's")
    p.add_argument("--suite", required=True)
    p.add_argument("--tasks", default="all", help="'all' (paper tasks), a group, or a comma list")
    p.add_argument("--episodes", type=int, default=50, help="attempts per task")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="output directory for the CSV and Markdown table")
    p.set_defaults(func=cmd_expert_success)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except HarnessError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
