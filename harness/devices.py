"""Where a run computes and in what precision: `--device auto|cpu|cuda|cuda:N`,
`--precision fp32|bf16|fp16` (budget key `train.precision`).

The forward pass runs under autocast in the chosen precision; parameters, the loss, the EMA update
and checkpoints stay fp32, and fp16 gets a gradient scaler. Checkpoints are saved from any device
and loaded onto any other (`map_location`).
"""

from __future__ import annotations

import contextlib
import os
import re

from harness.errors import HarnessError

DEVICE_CHOICES = "auto, cpu, cuda or cuda:N"
PRECISIONS = ("fp32", "bf16", "fp16")
_CUDA = re.compile(r"^cuda(?::(\d+))?$")


def check_device_spec(spec: str) -> str:
    """The spelling alone (no torch import), for checking flags before any work."""
    if spec not in ("auto", "cpu") and not _CUDA.match(spec):
        raise HarnessError(f"--device {spec!r}: expected {DEVICE_CHOICES}")
    return spec


def resolve_device(spec: str):
    """`auto`: the first CUDA device when present, else the CPU. Asking for CUDA where there is none
    (or for a GPU index that does not exist) is one HarnessError."""
    import torch

    check_device_spec(spec)
    if spec == "auto":
        return torch.device("cuda:0" if torch.cuda.is_available() else "cpu")
    if spec == "cpu":
        return torch.device("cpu")
    if not torch.cuda.is_available():
        raise HarnessError(f"--device {spec}: CUDA is not available on this machine (torch {torch.__version__}, "
                           f"built {'with' if torch.version.cuda else 'without'} CUDA); use --device cpu or auto")
    index = int(_CUDA.match(spec).group(1) or 0)
    if index >= torch.cuda.device_count():
        raise HarnessError(f"--device {spec}: this machine has {torch.cuda.device_count()} CUDA device(s)")
    return torch.device(f"cuda:{index}")


def analysis_device(run, trained_on: str, requested: str | None):
    """The device an analysis of a finished run computes on: `requested`, else the one the run trained
    on, where its probe drew its noise and timesteps (another device draws other noise, so the numbers
    are not the same measure). That one missing here is one HarnessError saying so."""
    try:
        return resolve_device(requested or trained_on)
    except HarnessError as exc:
        if requested:
            raise
        raise HarnessError(f"{run} trained on {trained_on}: analyse it on a machine with that device or name one with "
                           "--device (another device draws other noise, so its numbers are not the same measure as "
                           f"training's) [{exc}]") from exc


def device_name(device) -> str:
    """What the run record keeps besides `cuda:0`: the GPU's model, or the CPU's architecture."""
    import platform

    import torch

    if device.type == "cuda":
        return torch.cuda.get_device_name(device)
    return f"cpu ({platform.machine()}, {torch.get_num_threads()} torch threads)"


def check_precision(precision: str) -> str:
    if precision not in PRECISIONS:
        raise HarnessError(f"precision {precision!r}: expected one of {', '.join(PRECISIONS)}")
    return precision


def autocast(device, precision: str):
    """The forward pass's autocast context (a no-op for fp32)."""
    import torch

    if check_precision(precision) == "fp32":
        return contextlib.nullcontext()
    dtype = torch.bfloat16 if precision == "bf16" else torch.float16
    return torch.autocast(device_type=device.type, dtype=dtype)


def grad_scaler(device, precision: str):
    """fp16 needs loss scaling against underflowing gradients; bf16 and fp32 do not (disabled scaler)."""
    import torch

    return torch.amp.GradScaler(device.type, enabled=precision == "fp16")


def egl_device_for_worker(worker: int) -> str | None:
    """The GPU an evaluation worker renders on (MUJOCO_EGL_DEVICE_ID): workers spread over the
    visible GPUs; None without CUDA."""
    import torch

    if not torch.cuda.is_available():
        return None
    visible = os.environ.get("CUDA_VISIBLE_DEVICES")
    ids = [i.strip() for i in visible.split(",") if i.strip()] if visible else \
        [str(i) for i in range(torch.cuda.device_count())]
    return ids[worker % len(ids)] if ids else None
