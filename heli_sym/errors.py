"""User-facing errors and their documented exit statuses (see docs/exit-status.md)."""


class HeliSymError(Exception):
    """An error a user can cause; the CLI prints its message on one line."""

    exit_status = 1


class ConfigError(HeliSymError):
    """Bad configuration or parameter value (exit status 2)."""

    exit_status = 2


class ConvergenceError(HeliSymError):
    """A numerical solve (rootfinder) did not converge (exit status 4)."""

    exit_status = 4


class DivergedError(HeliSymError):
    """A simulation left its documented bounds (exit status 3)."""

    exit_status = 3


class BuildError(HeliSymError):
    """The C toolchain is missing or failed (exit status 5)."""

    exit_status = 5


class DataError(HeliSymError):
    """A results or knowledge file is corrupt, truncated or does not match (exit status 6)."""

    exit_status = 6


class StepError(HeliSymError):
    """The integrator stopped: its step budget ran out or its step size underflowed (exit status 7).

    Not a divergence of the loop: the states were still within their bounds."""

    exit_status = 7


def raise_for_status(status: str, t_reached: float, reason: str, what: str = "simulation", suffix: str = "") -> None:
    """The error of a run that did not end "ok": StepError (exit 7) for an exhausted step budget
    or a step-size underflow, DivergedError (exit 3) otherwise. ``suffix`` ends the message."""
    if status == "ok":
        return
    verb, cls = ("stopped", StepError) if status in ("step_budget", "step_underflow") else ("diverged", DivergedError)
    raise cls(f"{what} {verb} at t = {t_reached:.6g} s ({reason}){suffix}")
