"""A roofline of the training step on this CPU (issue 34): how far each policy's step is from what this
machine reaches on the step's own convolution and matmul shapes.

    python bench/roofline.py [--policies dp,dp_depth,h3dp,dp3] [--repeats 5] [--threads N] [--budget cpu]
                             [--out results/bench/roofline.md]

Per policy, at the budget's size (the `cpu` budget: batch 64, Meta-World, 84x84 images), one train step
as bench/timing.py's train_step_fn takes it (forward, backward, the AdamW step):

- FLOPs per step, counted by `torch.utils.flop_counter.FlopCounterMode`: convolutions and matmuls
  (mm, addmm, bmm, baddbmm, and whatever else it has a formula for); elementwise ops, norms and the
  AdamW step count zero. Grouped by layer kind: Conv2d, Conv1d (with ConvTranspose1d), Linear/matmul,
  other. The kind is read off each counted op's arguments (a convolution's input dims); the counter's
  per-module breakdown is kept as a cross-check of the forward convolutions only, since in backward it
  keeps a module whose inputs need no gradient (the first conv on the image, the first Linear of the
  step embedding) among the "parents" of every later backward op (it counts dp's conv backward ~10x
  in its module sums; the global per-op totals are right).
- Seconds per step: the median over --repeats steps after a warmup, at --threads (torch's default when
  not given). Time per layer kind: the self CPU time of one profiled step (`torch.profiler`), each aten
  op charged to its outermost ancestor among convolution forward / backward (2D or 1D by the input's
  dims), matmul ops, group/layer norm, the AdamW step, and elementwise/other.
- This CPU's peak for the same shapes: every distinct Conv2d / Conv1d / ConvTranspose1d / Linear call
  of the step (captured by forward hooks: the module, its input's shape, memory format and whether it
  needs a gradient) timed alone, forward and forward+backward, times the number of calls; the step's
  achieved FLOP/s over that FLOP-weighted isolated FLOP/s is its share of the peak for its shapes. Plus
  a square fp32 matmul (--gemm, 2048) as the machine's GEMM peak. Matmuls outside those modules (a
  functional bmm) count in the step's FLOPs but have no isolated shape: the "captured" column says how
  much of the step's FLOPs the isolated shapes cover.

It asserts nothing; the numbers are of this one run, on this machine, beside whatever else ran on it.
"""

from __future__ import annotations

import argparse
import math
import platform
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from policy_latency import SUITE, synthetic_batch  # bench/ is this script's sys.path[0]
from timing import median_seconds, train_step_fn
from torch import nn
from torch.utils import flop_counter

from harness.atomic import now, write_text_atomic
from harness.budgets import resolve
from harness.policy_factory import build_policy, policy_context

POLICIES = ("dp", "dp_depth", "h3dp", "dp3")
FLOP_KINDS = ("Conv2d", "Conv1d", "Linear/matmul", "other")
MATMUL_OPS = ("mm", "addmm", "bmm", "baddbmm")
# Time categories of the profiled step, in table order.
TIME_KINDS = ("conv2d fwd", "conv2d bwd", "conv1d fwd", "conv1d bwd", "matmul", "group/layer norm",
              "AdamW step", "elementwise/other")
# In-step time of a FLOP kind: the profiler categories its FLOPs run in.
KIND_TIME = {"Conv2d": ("conv2d fwd", "conv2d bwd"), "Conv1d": ("conv1d fwd", "conv1d bwd"),
             "Linear/matmul": ("matmul",)}
CAPTURED = {nn.Conv2d: "Conv2d", nn.Conv1d: "Conv1d", nn.ConvTranspose1d: "Conv1d", nn.Linear: "Linear/matmul"}


def conv_kind(x_shape) -> str:
    return "Conv2d" if len(x_shape) == 4 else "Conv1d" if len(x_shape) == 3 else "other"


@dataclass
class Flops:
    """FLOPs of one step: by (kind, "forward"/"backward"), the counter's total, and its per-module
    forward convolution FLOPs by module class (the cross-check)."""

    by_kind: dict = field(default_factory=lambda: defaultdict(int))
    total: int = 0
    module_forward_conv: dict = field(default_factory=lambda: defaultdict(int))

    def kind(self, kind: str) -> int:
        return self.by_kind[kind, "forward"] + self.by_kind[kind, "backward"]

    def shares(self) -> dict[str, float]:
        return {kind: self.kind(kind) / self.total for kind in FLOP_KINDS} if self.total else {}


def _recording_mapping(flops: Flops) -> dict:
    """FlopCounterMode formulas for convolutions and matmuls that count as torch's do and also record
    the layer kind (from the op's own arguments) and the direction of each op."""

    def recorder(op, kind_of):
        base = flop_counter.flop_registry[op]

        def formula(*args, out_shape=None, **kwargs):
            count = base(*args, out_val=out_shape, **kwargs)
            backward = op is torch.ops.aten.convolution_backward or torch._C._current_graph_task_id() != -1
            flops.by_kind[kind_of(args), "backward" if backward else "forward"] += count
            return count

        return formula

    aten = torch.ops.aten
    mapping = {aten.convolution: recorder(aten.convolution, lambda args: conv_kind(args[0])),
               aten.convolution_backward: recorder(aten.convolution_backward, lambda args: conv_kind(args[1]))}
    for name in MATMUL_OPS:
        mapping[getattr(aten, name)] = recorder(getattr(aten, name), lambda args: "Linear/matmul")
    return mapping


class _Root(nn.Module):
    """The step as one module's forward: the counter's module tracker then names every submodule by
    its path under the policy (its roots would otherwise be the first modules run, named by class, and
    two encoders of one class would share a name)."""

    def __init__(self, policy: nn.Module, step):
        super().__init__()
        self.policy, self._step = policy, step

    def forward(self):
        self._step()


@dataclass
class Shape:
    """One distinct Conv/Linear call of the step: the module (its hyper-parameters and weights' layout),
    the input's shape and layout, whether it needs a gradient; and how many times the step made it."""

    module: nn.Module
    input_shape: tuple
    output_shape: tuple
    channels_last: bool
    input_grad: bool
    calls: int = 0

    @property
    def kind(self) -> str:
        return CAPTURED[type(self.module)]

    def forward_flops(self) -> int:
        """The forward FLOPs as conv/matmul arithmetic gives them: 2 * out elements * multiply-adds each."""
        m = self.module
        if isinstance(m, nn.Linear):
            return 2 * math.prod(self.output_shape) * m.in_features
        if isinstance(m, nn.ConvTranspose1d):  # each input element meets the whole (out / groups) filter
            return 2 * math.prod(self.input_shape[:1] + self.input_shape[2:]) * m.in_channels * \
                (m.out_channels // m.groups) * math.prod(m.kernel_size)
        return 2 * math.prod(self.output_shape) * (m.in_channels // m.groups) * math.prod(m.kernel_size)


def _capture_hooks(policy: nn.Module, shapes: dict):
    def hook(module, inputs, output):
        x = inputs[0]
        channels_last = x.dim() == 4 and x.is_contiguous(memory_format=torch.channels_last) and not x.is_contiguous()
        key = (id(module), tuple(x.shape), channels_last, x.requires_grad)
        if key not in shapes:
            shapes[key] = Shape(module, tuple(x.shape), tuple(output.shape), channels_last, x.requires_grad)
        shapes[key].calls += 1

    return [m.register_forward_hook(hook) for m in policy.modules() if type(m) in CAPTURED]


def count_step(policy: nn.Module, step) -> tuple[Flops, list[Shape]]:
    """Run `step` once under FlopCounterMode with shape-capturing hooks: its FLOPs and its distinct
    Conv/Linear calls (modules of equal hyper-parameters merged)."""
    flops, shapes = Flops(), {}
    root = _Root(policy, step)
    handles = _capture_hooks(policy, shapes)
    try:
        with flop_counter.FlopCounterMode(display=False, custom_mapping=_recording_mapping(flops)) as counter:
            root()
    finally:
        for handle in handles:
            handle.remove()
    counts = counter.get_flop_counts()
    flops.total = counter.get_total_flops()
    recorded = sum(flops.by_kind.values())
    flops.by_kind["other", "forward"] += flops.total - recorded  # ops with a formula we do not map
    for name, ops in counts.items():
        if not name.startswith("_Root."):  # Global, the root, a module run from outside the policy
            continue
        try:
            module = root.get_submodule(name.split(".", 1)[1])
        except AttributeError:  # a name the tracker gave a module shared between paths
            continue
        if type(module) in CAPTURED and type(module) is not nn.Linear:
            flops.module_forward_conv[type(module).__name__] += ops.get(torch.ops.aten.convolution, 0)
    merged: dict = {}
    for shape in shapes.values():
        key = (type(shape.module), repr(shape.module), _weight_layout(shape.module), shape.input_shape,
               shape.channels_last, shape.input_grad, shape.module.weight.requires_grad)
        if key in merged:
            merged[key].calls += shape.calls
        else:
            merged[key] = shape
    return flops, list(merged.values())


def _weight_layout(module: nn.Module) -> bool:
    w = module.weight
    return w.dim() == 4 and w.is_contiguous(memory_format=torch.channels_last) and not w.is_contiguous()


def _category(event) -> str:
    """The time category of a profiler event: that of its outermost categorised ancestor (itself included)."""
    found, node = "elementwise/other", event
    while node is not None:
        name = node.name
        if name == "aten::convolution" or name == "aten::convolution_backward":
            shapes = node.input_shapes or [[]]
            dims = len(shapes[0]) - 2
            direction = "bwd" if name.endswith("backward") else "fwd"
            found = f"conv{dims}d {direction}" if dims in (1, 2) else "elementwise/other"
        elif name in ("aten::linear", "aten::matmul", "aten::einsum") or name in {f"aten::{op}" for op in MATMUL_OPS}:
            found = "matmul"
        elif "group_norm" in name or "layer_norm" in name:
            found = "group/layer norm"
        elif name.startswith("Optimizer.step#"):
            found = "AdamW step"
        node = node.cpu_parent
    return found


def profile_step(step) -> tuple[dict[str, float], float, Counter]:
    """Self CPU seconds of one step by time category, the step's wall seconds under the profiler, and
    the self seconds of the ops that fell in elementwise/other, by op name."""
    import time

    activities = [torch.profiler.ProfilerActivity.CPU]
    with torch.profiler.profile(activities=activities, record_shapes=True) as prof:
        started = time.perf_counter()
        step()
        wall = time.perf_counter() - started
    seconds, other = dict.fromkeys(TIME_KINDS, 0.0), Counter()
    for event in prof.events():
        category = _category(event)
        seconds[category] += event.self_cpu_time_total / 1e6
        if category == "elementwise/other":
            other[event.name] += event.self_cpu_time_total / 1e6
    return seconds, wall, other


def _per_call_seconds(fn, repeats: int) -> float:
    """Median seconds of one call, calls batched so each timed sample lasts at least ~10 ms."""
    import time

    fn()
    started = time.perf_counter()
    fn()
    once = time.perf_counter() - started
    n = max(1, min(1000, int(0.01 / max(once, 1e-7))))
    return median_seconds(lambda: [fn() for _ in range(n)], repeats, warmup=0) / n


def isolated(shape: Shape, repeats: int) -> dict:
    """One shape alone: its forward and backward FLOPs (counted as in the step) and seconds."""
    module = shape.module
    x = torch.randn(shape.input_shape)
    if shape.channels_last:
        x = x.contiguous(memory_format=torch.channels_last)
    x.requires_grad_(shape.input_grad)
    grad = torch.randn_like(module(x))

    def forward():
        return module(x)

    def forward_backward():
        out = module(x)
        if out.requires_grad:
            out.backward(grad)
        x.grad = None
        for p in module.parameters():
            p.grad = None

    flops = Flops()
    with flop_counter.FlopCounterMode(display=False, custom_mapping=_recording_mapping(flops)):
        forward_backward()
    fwd_flops = sum(v for (_, d), v in flops.by_kind.items() if d == "forward")
    fwd = _per_call_seconds(forward, repeats)
    both = _per_call_seconds(forward_backward, repeats)
    return {"fwd_flops": fwd_flops, "bwd_flops": sum(flops.by_kind.values()) - fwd_flops,
            "fwd_s": fwd, "bwd_s": max(both - fwd, 0.0)}


def gemm_peak(n: int, repeats: int) -> float:
    """FLOP/s of an n x n fp32 matmul."""
    a, b = torch.randn(n, n), torch.randn(n, n)
    return 2 * n ** 3 / median_seconds(lambda: torch.mm(a, b), max(3, repeats))


def build_step(policy_name: str, budget: str):
    config = resolve(budget, "metaworld", policy_name)
    policy = build_policy(config, policy_context(config, SUITE, 4, 4))
    policy.fit_normalizer({k: {"min": -np.ones(4), "max": np.ones(4)} for k in ("action", "proprio")})
    if policy.training_phases:
        policy.set_phase(policy.training_phases[-1])
    batch = synthetic_batch(config, config.train.batch_size)
    return policy, train_step_fn(policy, lambda: policy.compute_loss(batch)[0])


def measure(policy_name: str, budget: str, repeats: int) -> dict:
    policy, step = build_step(policy_name, budget)
    seconds = median_seconds(step, repeats)
    time_by, _, other = profile_step(step)
    flops, shapes = count_step(policy, step)
    per_kind = defaultdict(lambda: {"flops": 0, "seconds": 0.0})
    for shape in shapes:
        alone = isolated(shape, repeats)
        per_kind[shape.kind]["flops"] += shape.calls * (alone["fwd_flops"] + alone["bwd_flops"])
        per_kind[shape.kind]["seconds"] += shape.calls * (alone["fwd_s"] + alone["bwd_s"])
    iso_flops = sum(k["flops"] for k in per_kind.values())
    iso_seconds = sum(k["seconds"] for k in per_kind.values())
    profiled = sum(time_by.values())
    time_share = {kind: s / profiled for kind, s in time_by.items()}
    return {"policy": policy_name, "flops": flops, "shapes": len(shapes), "seconds": seconds,
            "achieved": flops.total / seconds, "isolated": iso_flops / iso_seconds if iso_seconds else float("nan"),
            "captured": iso_flops / flops.total if flops.total else float("nan"),
            "time_share": time_share, "isolated_by_kind": dict(per_kind),
            "other_top": [(name, s / profiled) for name, s in other.most_common(4)]}


def render(rows: list[dict], gemm: float, header: list[str]) -> str:
    g = 1e9
    lines = [*(f"{line}  " for line in header), "",
             "| policy | GFLOP/step | step (s) | achieved GFLOP/s | isolated-shapes GFLOP/s | of isolated peak "
             "| of GEMM peak | top kind by time | captured FLOPs |",
             "|---|---:|---:|---:|---:|---:|---:|---|---:|"]
    for r in rows:
        top = max(r["time_share"], key=r["time_share"].get)
        lines.append(f"| {r['policy']} | {r['flops'].total / g:.2f} | {r['seconds']:.3f} | {r['achieved'] / g:.1f} "
                     f"| {r['isolated'] / g:.1f} | {100 * r['achieved'] / r['isolated']:.0f}% "
                     f"| {100 * r['achieved'] / gemm:.0f}% | {top} {100 * r['time_share'][top]:.0f}% "
                     f"| {100 * r['captured']:.0f}% ({r['shapes']} shapes) |")
    lines += ["", "Time share of the profiled step by layer kind (self CPU time of aten ops):", "",
              "| policy | " + " | ".join(TIME_KINDS) + " |", "|---|" + "---:|" * len(TIME_KINDS)]
    for r in rows:
        lines.append(f"| {r['policy']} | " + " | ".join(f"{100 * r['time_share'][k]:.1f}%" for k in TIME_KINDS) + " |")
    lines.append("")
    for r in rows:
        ops = ", ".join(f"{name} {100 * share:.1f}%" for name, share in r["other_top"])
        lines.append(f"{r['policy']}: largest elementwise/other ops (share of the step): {ops}  ")
    lines += ["", "Per FLOP kind: share of the step's FLOPs, in-step GFLOP/s (its FLOPs over its time share of the "
              "median step) and isolated GFLOP/s of its captured shapes:", "",
              "| policy | kind | FLOP share | in-step GFLOP/s | isolated GFLOP/s |", "|---|---|---:|---:|---:|"]
    for r in rows:
        for kind, share in r["flops"].shares().items():
            if not r["flops"].kind(kind):
                continue
            spent = sum(r["time_share"][t] for t in KIND_TIME.get(kind, ())) * r["seconds"]
            alone = r["isolated_by_kind"].get(kind)
            in_step = f"{r['flops'].kind(kind) / spent / g:.1f}" if spent else "-"
            iso = f"{alone['flops'] / alone['seconds'] / g:.1f}" if alone and alone["seconds"] else "-"
            lines.append(f"| {r['policy']} | {kind} | {100 * share:.1f}% | {in_step} | {iso} |")
    return "\n".join(lines) + "\n"


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policies", default=",".join(POLICIES))
    parser.add_argument("--budget", default="cpu")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, help="torch threads (default: torch's own)")
    parser.add_argument("--gemm", type=int, default=2048, help="side of the square matmul of the GEMM peak")
    parser.add_argument("--out", type=Path, help="also write the tables (markdown) here: results/bench/roofline.md")
    args = parser.parse_args(argv)
    policies = args.policies.split(",")
    if unknown := [p for p in policies if p not in POLICIES]:
        raise SystemExit(f"error: --policies: unknown {', '.join(unknown)}; known: {', '.join(POLICIES)}")
    if args.threads:
        torch.set_num_threads(args.threads)
    header = [f"# Training-step roofline ({args.budget} budget, Meta-World, fp32, AdamW)",
              f"torch {torch.__version__}, {torch.get_num_threads()} threads, CPU: {cpu_model()}, {now()}",
              f"median of {args.repeats} steps after a warmup; numbers of this one run"]
    gemm = gemm_peak(args.gemm, args.repeats)
    header.append(f"GEMM peak: {args.gemm}x{args.gemm} fp32 matmul at {gemm / 1e9:.1f} GFLOP/s")
    rows = []
    for name in policies:
        rows.append(measure(name, args.budget, args.repeats))
        print(f"measured {name}", flush=True)
    text = render(rows, gemm, header)
    print(text, end="")
    if args.out:
        write_text_atomic(args.out, text)


if __name__ == "__main__":
    main()
