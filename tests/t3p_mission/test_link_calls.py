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
    """Issue 14: on a lossy radio both a command and its answer can be lost past
    MAVSDK's re-sends. The link sends arm and takeoff again, `command_retries` times,
    unless the telemetry shows the command took effect; a call still running past the
    link's own deadline is never doubled."""
    link, _ = _link(5.0)
    link.command_retries = 2
    sent: list[int] = []

    def make(fail_times: int):
        async def call() -> None:
            sent.append(1)
            if len(sent) <= fail_times:
                raise CommandTimeoutError("takeoff", "TIMEOUT", "the vehicle did not answer")
        return call

    await link._call_again("takeoff", make(2), lambda: False)
    assert len(sent) == 3                                  # two lost, the third answered
    sent.clear()
    with pytest.raises(CommandTimeoutError, match="no answer to 3 tries"):
        await link._call_again("takeoff", make(99), lambda: False)
    assert len(sent) == 3
    sent.clear()
    await link._call_again("takeoff", make(99), lambda: True)   # arrived, answer lost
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
        await link._call_again("takeoff", running(), lambda: False)
    assert len(sent) == 1

