"""The one base class for user mistakes: scripts print its message on one line, exit 2."""


class UserError(ValueError):
    """Bad input from the user: a flag, a config value, a file. The message says what is wrong
    and what is allowed; scripts show it without a traceback."""
