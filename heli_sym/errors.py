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
