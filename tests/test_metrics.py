import pytest

from harness.evaluate.metrics import across_seeds, top_k_success
from harness.suites.base import SuiteConfig


def test_top_five_mean_on_a_known_series():
    series = [0.0, 0.1, 0.9, 0.3, 1.0, 0.8, 0.2, 0.95, 0.85]
    assert top_k_success(series, 5) == pytest.approx((1.0 + 0.95 + 0.9 + 0.85 + 0.8) / 5)
    assert top_k_success(series, 1) == 1.0


def test_fewer_evaluations_than_k_use_all():
    assert top_k_success([0.2, 0.4], 5) == pytest.approx(0.3)


def test_protocol_per_benchmark_is_the_suites_yaml():
    names = ("metaworld", "smoke", "adroit", "maniskill", "robosuite")
    top_k = {name: SuiteConfig.packaged(name).top_k for name in names}
    assert top_k == {"metaworld": 5, "smoke": 5, "adroit": 5, "maniskill": 1, "robosuite": 1}


def test_a_record_older_than_the_protocol_keys_takes_them_from_its_packaged_suite():
    """top_k by the simulator (as code looked it up before it was a suite key), the benchmark by the suite."""
    import dataclasses

    raw = dataclasses.asdict(SuiteConfig.packaged("smoke"))
    del raw["top_k"], raw["benchmark"]
    old = SuiteConfig.from_record(raw, "an old record")
    assert (old.top_k, old.benchmark) == (5, None)
    assert SuiteConfig.from_record({**raw, "top_k": 2}, "a record").top_k == 2


def test_across_seeds_mean_and_population_std():
    assert across_seeds([80.0, 90.0, 100.0]) == pytest.approx((90.0, 8.16496580927726))
    assert across_seeds([50.0]) == (50.0, 0.0)
    with pytest.raises(ValueError):
        top_k_success([], 5)
