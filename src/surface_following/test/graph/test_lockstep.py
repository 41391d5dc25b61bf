"""The stamp contract's arithmetic and the stamp store."""

from __future__ import annotations

import pytest

from surface_following.graph.lockstep import LockstepError, LockstepTiming, StampStore

MS = 1_000_000


def test_paper_rates_give_three_ft_samples_per_1_ms_step() -> None:
    timing = LockstepTiming.from_rates(1000.0, 3000.0, 10.0)
    assert timing.servo_period_ns == MS
    assert timing.ft_per_servo == 3
    assert timing.temperature_period_ns == 100 * MS


@pytest.mark.parametrize(
    ("sample_ns", "step_ns"),
    [(333_333, 0), (666_666, 0), (MS, 0), (MS + 333_333, MS), (2 * MS, MS), (0, 0)],
)
def test_a_sample_belongs_to_the_step_whose_command_was_applied(
    sample_ns: int, step_ns: int
) -> None:
    assert LockstepTiming.from_rates(1000.0, 3000.0).sampled_during(sample_ns) == step_ns


def test_temperature_in_force_is_the_last_reading_at_or_before_the_step() -> None:
    timing = LockstepTiming.from_rates(1000.0, 3000.0, 10.0)
    assert timing.temperature_stamp(0) == 0
    assert timing.temperature_stamp(99 * MS) == 0
    assert timing.temperature_stamp(100 * MS) == 100 * MS
    assert timing.temperature_due(200 * MS)
    assert not timing.temperature_due(201 * MS)


def test_previous_step_of_the_first_is_none() -> None:
    timing = LockstepTiming.from_rates(1000.0, 3000.0)
    assert timing.previous(0) is None
    assert timing.previous(5 * MS) == 4 * MS
    assert timing.step_stamp(7) == 7 * MS


@pytest.mark.parametrize(
    ("servo", "ft", "temperature", "message"),
    [
        (1000.0, 2500.0, 10.0, "integer multiple"),
        (1000.0, 500.0, 10.0, "integer multiple"),
        (1000.0, 3000.0, 300.0, "temperature_rate_hz=300.0 must divide"),
        (3000.0, 3000.0, 10.0, "non-integer period"),
    ],
)
def test_rates_that_do_not_form_a_lockstep_are_rejected(
    servo: float, ft: float, temperature: float, message: str
) -> None:
    with pytest.raises(LockstepError, match=message):
        LockstepTiming.from_rates(servo, ft, temperature)


def test_stamp_store_drops_only_older_items() -> None:
    store: StampStore[str] = StampStore()
    for stamp in (3, 1, 2):
        store.put(stamp, f"item {stamp}")
    store.drop_before(2)
    assert store.stamps() == [2, 3]
    assert store.get(1) is None
    assert store.get(3) == "item 3"
    assert 2 in store
    assert len(store) == 2


def test_latest_is_the_newest_item_not_older_than_the_limit() -> None:
    store: StampStore[str] = StampStore()
    for stamp in (1_000, 2_000, 3_000, 9_000):
        store.put(stamp, f"at {stamp}")
    assert store.latest(5_000, max_age_ns=2_500) == (3_000, "at 3000")
    assert store.latest(2_000, max_age_ns=0) == (2_000, "at 2000")


def test_latest_ignores_items_newer_than_the_step_and_finds_none_when_all_are_stale() -> None:
    store: StampStore[str] = StampStore()
    store.put(1_000, "old")
    store.put(9_000, "future")
    assert store.latest(5_000, max_age_ns=3_000) is None
