"""The link's MAVSDK calls outlive their callers safely: a call the app stopped waiting
for (the link's own command timeout, or a caller's `wait_for`) runs on in MAVSDK's thread
until MAVSDK answers, and `close()` waits for it before destroying MAVSDK. Destroyed
under a pending call, MAVSDK 4 never returns it, and the process cannot exit: the fault
campaign found this with acks delayed past MAVSDK's timeouts (the finish's hold).

MAVSDK's asyncio calls are executor jobs (`run_in_executor` around a blocking native
call); here the native call is a real blocking sleep in the loop's executor."""

from __future__ import annotations

import asyncio
import time

import pytest

from t3p_mission.link.errors import CommandTimeoutError
from t3p_mission.link.mavsdk_link import MavsdkLink


class _FakeMavsdk:
    def __init__(self) -> None:
        self.destroyed_at: float | None = None

    def destroy(self) -> None:
        self.destroyed_at = time.monotonic()


def _link(timeout_s: float) -> tuple[MavsdkLink, _FakeMavsdk]:
    link = MavsdkLink(command_timeout_s=timeout_s)
    m = _FakeMavsdk()
    link._mavsdk = m          # what connect() leaves behind, minus the real vehicle
    link._action = object()
    return link, m


def _native_call(seconds: float, finished: list[float]):
    """A MAVSDK-like blocking call in an executor thread."""
    def block() -> str:
        time.sleep(seconds)
        finished.append(time.monotonic())
        return "ok"
    return asyncio.get_running_loop().run_in_executor(None, block)


async def test_a_timed_out_call_is_awaited_before_mavsdk_is_destroyed() -> None:
    link, m = _link(timeout_s=0.1)
    finished: list[float] = []
    with pytest.raises(CommandTimeoutError):
        await link._call("hold", _native_call(0.6, finished))
    assert not finished and m.destroyed_at is None
    await link.close()
    assert finished and m.destroyed_at is not None
    assert m.destroyed_at >= finished[0], "MAVSDK destroyed under a running call"


async def test_a_cancelled_caller_leaves_the_call_tracked() -> None:
    link, m = _link(timeout_s=5.0)
    finished: list[float] = []
    with pytest.raises(TimeoutError):
        async with asyncio.timeout(0.1):          # the mission's own 2 s bound, shorter
            await link._call("hold", _native_call(0.5, finished))
    assert len(link._inflight) == 1
    await link.close()
    assert finished and m.destroyed_at >= finished[0]
    assert not link._inflight


async def test_a_late_failure_is_collected_not_reported(caplog) -> None:
    link, _m = _link(timeout_s=0.05)
    handled: list[dict] = []
    loop = asyncio.get_running_loop()
    loop.set_exception_handler(lambda _l, ctx: handled.append(ctx))

    def fail() -> None:
        time.sleep(0.2)
        raise RuntimeError("late MAVSDK failure")
    with pytest.raises(CommandTimeoutError):
        await link._call("disarm", loop.run_in_executor(None, fail))
    await link.close()
    import gc
    gc.collect()
    await asyncio.sleep(0)
    assert not handled, handled          # no "exception was never retrieved"


async def test_a_command_is_sent_again_after_mavsdk_gives_up_unless_it_took_effect() -> None:
    """Issue 14: on a lossy radio a command can be lost past MAVSDK's re-sends: the link
    sends arm and takeoff again, `command_retries` times, while the telemetry does not
    show it done. Done but unanswered, it is never sent again (a late answer to it would
    pass for the next one's): the arm is an error, the takeoff stands on the telemetry.
    A call still running past the link's own deadline is never doubled."""
    link, _ = _link(5.0)
    link.command_retries = 2
    sent: list[int] = []

    def make(fail_times: int):
        # MAVSDK's TIMEOUT after its own re-sends (not the link's deadline)
        async def call() -> None:
            sent.append(1)
            if len(sent) <= fail_times:
                raise CommandTimeoutError("arm", "TIMEOUT", "the vehicle did not answer")
        return call

    await link._call_again("arm", make(2), lambda: False, effect_confirms=False)
    assert len(sent) == 3                                  # two lost, the third answered
    sent.clear()
    with pytest.raises(CommandTimeoutError, match="no answer to 3 tries"):
        await link._call_again("arm", make(99), lambda: False, effect_confirms=False)
    assert len(sent) == 3
    sent.clear()
    with pytest.raises(CommandTimeoutError, match="did it but did not answer"):
        await link._call_again("arm", make(99), lambda: True, effect_confirms=False)
    assert len(sent) == 1                                  # never sent again
    sent.clear()
    await link._call_again("takeoff", make(99), lambda: True, effect_confirms=True)
    assert len(sent) == 1

    def running():
        err = CommandTimeoutError("takeoff", "TIMEOUT", "no answer in 5 s")
        err.call_running = True

        async def call() -> None:
            sent.append(1)
            raise err
        return call
    sent.clear()
    with pytest.raises(CommandTimeoutError, match="no answer in 5 s"):
        await link._call_again("takeoff", running(), lambda: False, effect_confirms=True)
    assert len(sent) == 1


async def test_a_second_sender_with_the_link_s_system_id_is_an_event() -> None:
    """Issue 17: MAVSDK logs each new UDP remote with its first message's system id; a
    second one with the link's id while the first still sends is DUPLICATE_SYSTEM, once
    per new sender; one MAVSDK dropped (10 s silent) no longer counts."""
    from t3p_mission.link import EventKind
    from t3p_mission.link.mavsdk_link import _forward_mavsdk_log, _links_watching
    link = MavsdkLink()
    link.system_id = 1
    link._loop = asyncio.get_running_loop()
    _links_watching.add(link)
    try:
        def line(text: str) -> None:
            _forward_mavsdk_log(1, text, None, 0)

        line("New system on: 127.0.0.1:5000 (system ID: 1)")
        line("New system on: 127.0.0.1:6000 (system ID: 255)")    # a ground station
        await asyncio.sleep(0.05)
        assert link.duplicate_system is None
        line("New system on: 127.0.0.1:7000 (system ID: 1)")
        await asyncio.sleep(0.05)
        dups = [e for e in link.event_log if e.kind == EventKind.DUPLICATE_SYSTEM]
        assert len(dups) == 1 and "127.0.0.1:7000" in dups[0].detail
        assert "127.0.0.1:5000" in dups[0].detail and link.duplicate_system
        line("Removing inactive remote: 127.0.0.1:5000")
        line("Removing inactive remote: 127.0.0.1:7000")
        line("New system on: 127.0.0.1:8000 (system ID: 1)")    # a vehicle restarted
        await asyncio.sleep(0.05)
        assert len([e for e in link.event_log if e.kind == EventKind.DUPLICATE_SYSTEM]) == 1
        other = MavsdkLink()                       # two links: lines are not attributed
        _links_watching.add(other)
        line("New system on: 127.0.0.1:9000 (system ID: 1)")
        await asyncio.sleep(0.05)
        assert len([e for e in link.event_log if e.kind == EventKind.DUPLICATE_SYSTEM]) == 1
    finally:
        _links_watching.clear()
