import numpy as np

from feast_rl_ros.experiments.stats import compare, markdown, run_means


def test_t_test_flags_a_clear_difference_and_not_noise():
    rng = np.random.default_rng(0)
    ref = rng.normal(460, 52, 30)
    rows = compare(ref, {"worse": rng.normal(332, 134, 30), "same": rng.normal(460, 52, 30)})
    assert rows[0].significant is None
    assert rows[1].significant and rows[1].p_value < 0.05
    assert not rows[2].significant
    text = markdown(rows, paper={"proposed": "460 (52)"})
    assert "460 (52)" in text and "✓" in text


def test_run_means_uses_the_last_episodes():
    m = np.array([[1, 1, 10, 10], [2, 2, 20, 20]], dtype=float)
    np.testing.assert_array_equal(run_means(m, 2), [10, 20])
