"""A candidate lever for batch-1 chunk latency on a CPU (issue 14), measured, not adopted.

    python bench/batch1_conv1d.py [--sizes small,large] [--threads 1] [--repeats 5]

PyTorch picks its convolution kernel by a heuristic. A batch-1 Conv1d gets its native kernel, not
oneDNN's ("for some case, native is faster"); a U-Net's denoising steps at inference run at batch 1.
This prints, measured one after the other in this one run: one Conv1d (kernel 5) at batch 1, native
vs oneDNN (`torch.mkldnn_convolution`), over the widths of the U-Nets; and our DP's batch-1 chunk at
bench/lerobot_compare.py's configuration, with the PyTorch default and with every batch-1 Conv1d sent
to oneDNN (the two chunks' largest action difference shows they compute the same). It asserts nothing.

Not adopted in the policies yet: the U-Net is shared by every policy, so the change would mark every
run of the 3-seed study (issue 19) as older policy code while that study is still running.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import json

import torch
from lerobot_compare import SIZES, build_ours, spec_for  # bench/ is this script's sys.path[0]
from timing import median_seconds


@contextlib.contextmanager
def batch1_conv1d_on_onednn():
    """Within the block, a float32 batch-1 Conv1d with zero padding runs oneDNN's kernel."""
    default = torch.nn.Conv1d._conv_forward

    def forward(self, x, weight, bias):
        if x.dim() == 3 and x.shape[0] == 1 and x.dtype == torch.float32 and self.padding_mode == "zeros" \
                and isinstance(self.padding, tuple):
            return torch.mkldnn_convolution(x, weight, bias, self.padding, self.stride, self.dilation, self.groups)
        return default(self, x, weight, bias)

    torch.nn.Conv1d._conv_forward = forward
    try:
        yield
    finally:
        torch.nn.Conv1d._conv_forward = default


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", default="small,large")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    if unknown := [size for size in args.sizes.split(",") if size not in SIZES]:
        raise SystemExit(f"error: --sizes: unknown {', '.join(unknown)}; known: {', '.join(SIZES)}")
    torch.set_num_threads(args.threads)
    for channels, length in ((64, 16), (128, 8), (256, 4), (512, 8), (1024, 4)):
        conv = torch.nn.Conv1d(channels, channels, 5, padding=2).eval()
        x = torch.randn(1, channels, length)
        with torch.no_grad():
            native = median_seconds(functools.partial(conv, x), 50 * args.repeats, warmup=10)
            with batch1_conv1d_on_onednn():
                onednn = median_seconds(functools.partial(conv, x), 50 * args.repeats, warmup=10)
        print(json.dumps({"figure": "conv1d_batch1", "channels": channels, "length": length,
                          "native_us": 1e6 * native, "onednn_us": 1e6 * onednn, "onednn_over_native": onednn / native}))
    for size in args.sizes.split(","):
        spec = spec_for(size, argparse.Namespace(batch=2, repeats=args.repeats, threads=args.threads))
        policy, _, obs = build_ours(spec)
        policy.eval()
        with torch.no_grad():
            torch.manual_seed(0)
            default_actions = policy.predict_action(obs)
            default = median_seconds(functools.partial(policy.predict_action, obs), args.repeats)
            with batch1_conv1d_on_onednn():
                torch.manual_seed(0)
                routed_actions = policy.predict_action(obs)
                routed = median_seconds(functools.partial(policy.predict_action, obs), args.repeats)
        print(json.dumps({"figure": "dp_chunk_batch1", "size": size, "down_dims": SIZES[size],
                          "threads": torch.get_num_threads(), "default_ms": 1e3 * default, "onednn_ms": 1e3 * routed,
                          "onednn_over_default": routed / default,
                          "max_action_difference": float((default_actions - routed_actions).abs().max())}))


if __name__ == "__main__":
    main()
