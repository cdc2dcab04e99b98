"""The project's exception types, mapped to exit codes by the CLI."""


class DexrollError(Exception):
    """Base class of dexroll's errors; the CLI prints the message on one line."""

    exit_code = 1


class UsageError(DexrollError, ValueError):
    """Bad arguments or bad input data: the CLI exits with status 2."""

    exit_code = 2


class ConvergenceError(DexrollError):
    """A solver did not reach its goal; carries the best residual. Exit status 1."""

    exit_code = 1

    def __init__(self, message: str, residual: float = float("nan")):
        super().__init__(message)
        self.residual = residual
