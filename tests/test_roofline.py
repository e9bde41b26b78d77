"""bench/roofline.py's FLOP counting, shape capture and time categories agree with one another (dp, smoke
budget, one step each): the numbers it prints are not checked, only that its parts count the same step."""

import importlib.util
import math
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "bench"


@pytest.fixture(scope="module")
def roofline():
    import sys

    sys.path.insert(0, str(BENCH))  # the script imports its bench/ neighbours as top-level modules
    try:
        spec = importlib.util.spec_from_file_location("roofline", BENCH / "roofline.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules["roofline"] = module  # its dataclasses look their module up
        spec.loader.exec_module(module)
        yield module
    finally:
        sys.modules.pop("roofline", None)
        sys.path.remove(str(BENCH))


def test_flops_shapes_and_time_shares_agree(roofline):
    policy, step = roofline.build_step("dp", "smoke")
    step()  # warmup, as every measurement of the script follows one
    flops, shapes = roofline.count_step(policy, step)
    assert flops.total > 0
    assert flops.kind("Conv2d") > 0 and flops.kind("Conv1d") > 0 and flops.kind("Linear/matmul") > 0
    # The counter's forward conv2d FLOPs, by op arguments and by its module breakdown, are the arithmetic
    # of the captured Conv2d calls: 2 * B * Cout * Hout * Wout * (Cin / groups) * kh * kw each.
    by_shapes = sum(s.calls * 2 * s.output_shape[0] * math.prod(s.output_shape[1:])
                    * s.module.in_channels // s.module.groups * math.prod(s.module.kernel_size)
                    for s in shapes if s.kind == "Conv2d")
    assert by_shapes > 0
    assert flops.by_kind["Conv2d", "forward"] == by_shapes == flops.module_forward_conv["Conv2d"]
    assert sum(s.calls * s.forward_flops() for s in shapes if s.kind == "Conv1d") == flops.by_kind["Conv1d", "forward"]
    assert sum(flops.shares().values()) == pytest.approx(1.0)
    # The isolated shape counts the same FLOPs as its calls in the step did.
    conv = next(s for s in shapes if s.kind == "Conv2d")
    assert roofline.isolated(conv, repeats=1)["fwd_flops"] == conv.forward_flops()

    seconds, wall, _ = roofline.profile_step(step)
    assert set(seconds) == set(roofline.TIME_KINDS)
    assert seconds["conv2d fwd"] > 0 and seconds["conv1d bwd"] > 0 and seconds["AdamW step"] > 0
    # The categories hold the step's time: their self times add up to most of its wall time, not more.
    assert 0.5 * wall < sum(seconds.values()) <= 1.05 * wall


def test_unknown_policy_is_one_error_line(roofline):
    with pytest.raises(SystemExit, match=r"^error: --policies: unknown nope; known: dp, dp_depth, h3dp, dp3$"):
        roofline.main(["--policies", "dp,nope"])
