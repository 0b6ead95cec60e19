"""The planner's arm-command protocol (`ArmLink`) on a fake clock: ids unique across restarts,
acknowledgement by `arm/state.last_id`, resends, the timeout, and the restore after a restart."""

from __future__ import annotations

import pytest

from placemate.processes.planner.arm_link import ArmLink
from placemate.runtime.messages import ArmCommand, ArmState

pytestmark = pytest.mark.timeout(30)


class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def state(last_id: int | None, busy: bool = False, ok: bool = True, error: str | None = None) -> ArmState:
    return ArmState(joints={}, ee=(0.4, 0.9, 0.2), holding=True, busy=busy, last_id=last_id,
                    last_ok=ok, error=error)


def link(clock: FakeClock, first_id: int = 1000, timeout: float = 30.0) -> ArmLink:
    return ArmLink(clock, first_id, timeout=timeout, resend_period=1.0)


def test_ids_start_at_the_wall_clock_milliseconds_and_count_up() -> None:
    assert ArmLink.first_id(1765530000.25) == 1765530000250
    a = link(FakeClock(), first_id=ArmLink.first_id(1765530000.25))
    first = a.assign("home", None)
    stop = a.stop()
    second = a.assign("hover", (0.4, 0.9))
    assert [first.id, stop.id, second.id] == [1765530000250, 1765530000251, 1765530000252]
    assert a.next_id == 1765530000253


def test_a_command_goes_out_with_its_id_and_is_done_when_the_arm_reports_it_idle() -> None:
    clock = FakeClock()
    a = link(clock)
    p = a.assign("hover", (0.4, 0.9))
    assert a.pending == p and not a.acked
    assert a.send() == ArmCommand(id=p.id, kind="hover", xy=(0.4, 0.9))
    assert a.on_state(state(None)) is None and a.on_state(state(p.id - 1)) is None  # not about it
    assert not a.acked
    assert a.on_state(state(p.id, busy=True)) is None  # running: acknowledged, not done
    assert a.acked and a.pending == p
    done = a.on_state(state(p.id))
    assert done is not None and (done.command, done.ok, done.error) == (p, True, None)
    assert a.pending is None
    assert a.on_state(state(p.id)) is None  # a later state about it changes nothing


def test_a_failed_command_is_done_with_the_arm_s_reason() -> None:
    a = link(FakeClock())
    p = a.assign("place", (0.5, 0.5))
    a.send()
    done = a.on_state(state(p.id, ok=False, error="not holding an object; send home first"))
    assert done is not None and not done.ok and done.error == "not holding an object; send home first"


def test_resent_every_period_until_an_arm_state_mentions_it() -> None:
    clock = FakeClock()
    a = link(clock)
    p = a.assign("home", None)
    sent = a.send()
    clock.now += 0.99
    assert a.resend_due() is None
    clock.now += 0.02
    assert a.resend_due() == sent  # the same id
    assert a.resend_due() is None  # not again until another period has passed
    clock.now += 1.0
    assert a.resend_due() == sent
    a.on_state(state(p.id, busy=True))
    clock.now += 5.0
    assert a.resend_due() is None  # acknowledged: the arm has it


def test_not_done_within_the_timeout_of_its_last_sending_it_times_out() -> None:
    clock = FakeClock()
    a = link(clock, timeout=30.0)
    p = a.assign("hover", (0.4, 0.9))
    a.send()
    a.on_state(state(p.id, busy=True))  # running, but never finishing
    clock.now += 29.0
    assert a.timed_out() is None
    a.send()  # sent again (the arm restarted): the timeout counts from now
    clock.now += 29.0
    assert a.timed_out() is None
    clock.now += 1.0
    assert a.timed_out() == p
    assert a.pending is None and a.timed_out() is None and a.resend_due() is None


def test_a_stop_is_not_outstanding_and_forget_drops_the_command() -> None:
    clock = FakeClock()
    a = link(clock)
    p = a.assign("hover", (0.4, 0.9))
    a.send()
    stop = a.stop()
    assert stop.kind == "stop" and stop.xy is None and stop.id != p.id
    assert a.pending == p
    a.forget()
    clock.now += 100.0
    assert a.pending is None and a.resend_due() is None and a.timed_out() is None


def test_restored_after_a_restart_the_command_goes_out_again_with_its_id() -> None:
    clock = FakeClock()
    before = link(clock, first_id=5000)
    p = before.assign("place", (0.5, 0.9))
    before.send()
    next_id = before.next_id
    # The restarted planner's own ids start lower (its clock went back): the checkpoint's win.
    after = link(clock, first_id=4000)
    after.restore(p, next_id)
    assert after.pending == p and after.send() == ArmCommand(id=p.id, kind="place", xy=(0.5, 0.9))
    assert after.assign("home", None).id == next_id
    # A later start keeps its own, later ids.
    later = link(clock, first_id=9000)
    later.restore(None, next_id)
    assert later.pending is None and later.assign("home", None).id == 9000


def test_sending_with_nothing_outstanding_is_a_bug() -> None:
    with pytest.raises(RuntimeError, match="no arm command is outstanding"):
        link(FakeClock()).send()

