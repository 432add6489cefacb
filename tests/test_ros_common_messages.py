"""rlgp_ros_common.messages: the one conversion of seconds to a Duration message."""

from __future__ import annotations

from fractions import Fraction

import numpy as np

from rlgp_ros_common.messages import seconds_to_duration, stamp_seconds


def test_seconds_to_duration_carries_a_rounded_whole_second():
    """1 ns short of a second, after rounding to nanoseconds, is the whole second (it used to become 0 s)."""
    assert (seconds_to_duration(0.9999999999).sec, seconds_to_duration(0.9999999999).nanosec) == (1, 0)
    assert (seconds_to_duration(2.9999999996).sec, seconds_to_duration(2.9999999996).nanosec) == (3, 0)
    assert (seconds_to_duration(-1.5).sec, seconds_to_duration(-1.5).nanosec) == (-2, 500_000_000)


def test_seconds_to_duration_is_the_nearest_nanosecond():
    """Checked in exact rational arithmetic: sec + nanosec / 1e9 is the value to within half a nanosecond."""
    for seconds in np.random.default_rng(3).uniform(-5.0, 50.0, 500).tolist() + [0.0, 1.0, 12.25]:
        duration = seconds_to_duration(seconds)
        assert 0 <= duration.nanosec < 1_000_000_000
        exact = Fraction(duration.sec) + Fraction(duration.nanosec, 1_000_000_000)
        assert abs(exact - Fraction(seconds)) <= Fraction(1, 2_000_000_000) + Fraction(1, 10**12)
        assert abs(stamp_seconds(duration) - seconds) < 1e-9
