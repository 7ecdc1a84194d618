import numpy as np

from selfvoxelo.odometry.step_filter import StepFilter


def test_the_filter_averages_noisy_readings_of_a_steady_speed():
    """Readings of a 2 m step at 10 Hz with 0.3 m of noise: the filter's step ends within a few
    centimetres of 2 m, far closer than one reading is."""
    rng = np.random.default_rng(0)
    speed = StepFilter(acceleration_mps2=0.5)
    for _ in range(200):
        speed.predict(0.1)
        speed.measure(np.array([2.0, 0.0, 0.0]) + rng.normal(0.0, 0.3, 3), 0.1, error_m=0.3)
    assert np.linalg.norm(speed.step(0.1) - [2.0, 0.0, 0.0]) < 0.1
    assert np.allclose(speed.step(0.2), 2 * speed.step(0.1))  # a velocity: twice the step over twice the time


def test_a_reading_far_off_is_refused_until_it_persists():
    """A reading 3 m from a steady 1 m step is refused; three refusals in a row say the filter is
    the one that is wrong, and it starts again from the next reading."""
    speed = StepFilter(acceleration_mps2=1.0, restart_after=3)
    for _ in range(20):
        speed.predict(0.1)
        assert speed.measure(np.array([1.0, 0.0, 0.0]), 0.1, error_m=0.2)
    refusals = []
    for _ in range(4):
        speed.predict(0.1)
        refusals.append(speed.measure(np.array([4.0, 0.0, 0.0]), 0.1, error_m=0.2))
    assert refusals == [False, False, False, True]
    assert np.allclose(speed.step(0.1), [4.0, 0.0, 0.0])


def test_the_filter_has_no_step_before_its_first_reading():
    speed = StepFilter(acceleration_mps2=1.0)
    speed.predict(0.1)
    assert speed.step(0.1) is None
