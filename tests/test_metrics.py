import pytest

from harness.evaluate.metrics import across_seeds, top_k_for_suite, top_k_success


def test_top_five_mean_on_a_known_series():
    series = [0.0, 0.1, 0.9, 0.3, 1.0, 0.8, 0.2, 0.95, 0.85]
    assert top_k_success(series, 5) == pytest.approx((1.0 + 0.95 + 0.9 + 0.85 + 0.8) / 5)
    assert top_k_success(series, 1) == 1.0


def test_fewer_evaluations_than_k_use_all():
    assert top_k_success([0.2, 0.4], 5) == pytest.approx(0.3)


def test_protocol_per_benchmark():
    assert top_k_for_suite("metaworld") == 5 and top_k_for_suite("adroit") == 5 and top_k_for_suite("dexart") == 5
    assert top_k_for_suite("maniskill") == 1 and top_k_for_suite("robotwin") == 1


def test_across_seeds_mean_and_population_std():
    assert across_seeds([80.0, 90.0, 100.0]) == pytest.approx((90.0, 8.16496580927726))
    assert across_seeds([50.0]) == (50.0, 0.0)
    with pytest.raises(ValueError):
        top_k_success([], 5)
