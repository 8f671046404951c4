"""The error types every layer shares."""


class UserError(ValueError):
    """Bad input from the user: a flag, a config value, a file. The message says what is wrong
    and what is allowed; scripts show it on one line, without a traceback, and exit 2."""


class DivergenceError(RuntimeError):
    """The simulation blew up (NaN/inf state, a speed beyond the physical bound, or a
    controller that returned a non-finite voltage); the message names the time (and the arm
    in a batch). Scripts show it on one line and exit 1."""
