"""The twin's own exceptions. The twin never imports a web framework; the
server maps these to HTTP problems in one handler."""

from __future__ import annotations


class TwinError(Exception):
    """Root of every error the twin raises on purpose."""

    #: short machine-readable kind, used by the server for the problem `type`
    kind = "twin-error"


class ScenarioError(TwinError, ValueError):
    """A scenario file or override is invalid. The message names the key path."""

    kind = "invalid-scenario"


class UnknownName(TwinError, KeyError):
    """A module, hole, beam or scenario name that does not exist; lists valid ones."""

    kind = "not-found"

    #: the most valid names listed, and the most characters of the unknown name echoed
    LISTED, ECHOED = 50, 80

    def __init__(self, what: str, name: object, valid: list[str] | tuple[str, ...]):
        valid = list(valid)
        if isinstance(name, str) and len(name) > self.ECHOED:  # (the name itself is in a problem body too)
            name = name[:self.ECHOED - 3] + "..."
        self.what, self.name, self.valid = what, name, valid[:self.LISTED]
        shown = repr(name)
        more = f" (and {len(valid) - self.LISTED} more)" if len(valid) > self.LISTED else ""
        super().__init__(f"unknown {what} {shown}; valid: {', '.join(map(str, self.valid))}{more}")

    def __str__(self) -> str:  # KeyError quotes its message otherwise
        return self.args[0]


class InterlockError(TwinError):
    """A motion or action refused before it started; nothing moved."""

    kind = "interlock"


class EstopEngaged(InterlockError):
    """Motion refused, or stopped, because the emergency stop is engaged."""

    kind = "estop"


class Stopped(TwinError):
    """A batch run stopped on request (a campaign cancelled while it runs)."""

    kind = "cancelled"


class StrategyError(TwinError):
    """A sensing strategy could not complete (e.g. the spiral found no hole)."""

    kind = "strategy-failed"
