"""The drone link's errors, in the project hierarchy (`planner.errors.T3pError`).

The MAVSDK adapter translates every MAVSDK result and exception into one of these, so
the mission never sees a `mavsdk` type.
"""

from __future__ import annotations

from planner.errors import BadInputError, T3pError


class LinkError(T3pError):
    """Something went wrong between the app and the vehicle."""


class BadUrlError(BadInputError):
    """The connection URL cannot be used (e.g. `udpin://:P` instead of `udpin://0.0.0.0:P`)."""


class ConnectTimeoutError(LinkError):
    """No autopilot with the configured system id appeared in time."""


class NotConnectedError(LinkError):
    """A command was given before `connect()` or after `close()`."""


class LinkLostError(LinkError):
    """The vehicle stopped answering (no telemetry for longer than the loss timeout)."""


class TelemetryRateError(LinkError):
    """The vehicle's telemetry arrives slower than the mission needs (the link cannot
    carry it, or the vehicle ignored the rate request); `rates_hz` says what arrived."""

    def __init__(self, message: str, rates_hz: dict[str, float] | None = None) -> None:
        self.rates_hz = dict(rates_hz or {})
        super().__init__(message)


class HealthTimeoutError(LinkError):
    """The vehicle did not report healthy (armable, position, home) in time."""


class CommandError(LinkError):
    """A vehicle command failed; `command` names it, `result` is the reason."""

    def __init__(self, command: str, result: str, detail: str = "") -> None:
        self.command = command
        self.result = result
        msg = f"{command} failed: {result}"
        super().__init__(f"{msg} ({detail})" if detail else msg)


class CommandDeniedError(CommandError):
    """The vehicle refused the command."""


class CommandTimeoutError(CommandError):
    """The vehicle did not acknowledge the command in time."""

    #: True when the link's own deadline passed with the call still running in MAVSDK
    #: (False: MAVSDK gave up after its own re-sends, the call is over)
    call_running: bool = False


class OffboardDeniedError(CommandDeniedError):
    """The vehicle refused to enter offboard mode."""


class OffboardInactiveError(LinkError):
    """A setpoint was sent while offboard is not active: never started, stopped by
    the watchdog, left by the vehicle (pilot or failsafe) or lost with the link.
    `state` says which."""

    def __init__(self, state: object, reason: str) -> None:
        self.state = state
        self.reason = reason
        super().__init__(f"offboard is not active ({getattr(state, 'name', state)}): {reason}")
