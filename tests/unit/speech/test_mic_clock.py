"""The microphone's capture clock: when the first sample reached the device, from when reads
return (pure logic, no device)."""

from __future__ import annotations

import random

import pytest

from placemate.drivers.speech.mic import CaptureClock

pytestmark = pytest.mark.timeout(10)

RATE = 48000
BLOCK = 1440  # 30 ms
LATENCY = 0.04
FIRST = 1_000.0  # the true wall time of the first sample


def _reads(clock: CaptureClock, blocks: int, start_block: int, jitter: random.Random,
           first: float = FIRST, late_start: float = 0.0) -> None:
    """Reads as a device delivers them: block k is read no earlier than it was captured
    plus the latency, often later (scheduling), and the first ones all at once after a
    server filled its buffer (`late_start` s of audio waiting)."""
    waiting_blocks = int(late_start * RATE) // BLOCK
    for k in range(start_block, start_block + blocks):
        backlog = max(0, waiting_blocks - (k - start_block))
        captured_end = first + (k + 1 + backlog) * BLOCK / RATE
        clock.read(BLOCK, backlog * BLOCK, False, captured_end + LATENCY + jitter.uniform(0, 0.02))


def test_a_late_first_read_does_not_date_the_audio_late() -> None:
    clock = CaptureClock(RATE, LATENCY, FIRST - 0.1)
    _reads(clock, 200, 0, random.Random(1), late_start=1.5)
    assert clock.first is not None
    assert FIRST <= clock.first < FIRST + 0.005
    assert clock.wall(2.0) == pytest.approx(clock.first + 2.0)


def test_scheduling_delays_never_move_the_clock_early() -> None:
    clock = CaptureClock(RATE, LATENCY, FIRST - 0.1)
    _reads(clock, 500, 0, random.Random(2))
    assert clock.first is not None and clock.first >= FIRST


def test_an_overflow_takes_the_new_estimate_at_once() -> None:
    clock = CaptureClock(RATE, LATENCY, FIRST - 0.1)
    _reads(clock, 50, 0, random.Random(3))
    # 0.5 s of audio lost: the samples read from here on are 0.5 s later than counted.
    clock.read(BLOCK, 0, True, FIRST + 0.5 + 51 * BLOCK / RATE + LATENCY)
    assert clock.first == pytest.approx(FIRST + 0.5)


def test_a_device_faster_than_real_time_keeps_its_audio_in_order() -> None:
    """A file device: every read returns at once, so each read's estimate is earlier than
    the last; the clock stops at the stream's opening, and later audio stays later."""
    clock = CaptureClock(RATE, LATENCY, FIRST)
    walls = []
    for k in range(300):
        clock.read(BLOCK, 0, False, FIRST + 0.001 * k)
        walls.append(clock.wall((k + 1) * BLOCK / RATE))
    assert clock.first == FIRST - LATENCY
    assert walls == sorted(walls)
