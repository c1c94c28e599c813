"""core.stats: loss counted from header stamps, stamp ages."""

from __future__ import annotations

import pytest

from proxmap_ros.core.stats import StampAges, StampGaps

MS = 1_000_000


def feed(gaps: StampGaps, stamps) -> list[int]:
    return [gaps.add(t) for t in stamps]


def test_messages_missing_between_stamps_are_counted():
    gaps = StampGaps()
    stamps = [k * 100 * MS for k in range(20)]  # 10 Hz
    assert sum(feed(gaps, stamps)) == 0 and gaps.period_ns() == 100 * MS
    # a 3 s stall of the receiver at 10 Hz: the next stamps it sees are 30 periods on
    assert gaps.add(stamps[-1] + 3000 * MS) == 29
    assert feed(gaps, [stamps[-1] + 3100 * MS, stamps[-1] + 3300 * MS]) == [0, 1]
    assert (gaps.lost, gaps.gaps) == (30, 2)


def test_jitter_is_not_loss_and_interruptions_and_reordering_are_not_either():
    gaps = StampGaps()
    t = 0
    for k in range(50):  # 30 Hz with +-40% jitter
        t += int((33 + (13 if k % 2 else -13)) * MS)
        gaps.add(t)
    assert gaps.lost == 0
    gaps.add(t + 3600 * 1000 * MS)  # an hour later: the sensor was off, nothing was lost
    assert (gaps.lost, gaps.interruptions) == (0, 1)
    gaps.add(t)  # back in time (a bag loop): the estimate restarts
    assert gaps.out_of_order == 1 and gaps.period_ns() is None
    assert gaps.add(t + 10_000 * MS) == 0  # no period known yet: no guess


def test_no_loss_is_guessed_before_the_period_is_known():
    gaps = StampGaps(min_samples=5)
    assert feed(gaps, [0, 100 * MS, 1000 * MS]) == [0, 0, 0]
    assert gaps.lost == 0


def test_stamp_ages_summary():
    ages = StampAges(window=3)
    assert ages.summary() == {}
    for a in (0.5, 0.1, 0.2, -0.05):
        ages.add(a)
    assert ages.summary() == pytest.approx({"min": -0.05, "p50": 0.1, "max": 0.2})
