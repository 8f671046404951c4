"""The error types every layer shares, and :func:`short`, which cuts values quoted in their
messages."""

MAX_TEXT = 60  # characters of a value quoted in an error message


def short(value, limit: int = MAX_TEXT) -> str:
    """``repr(value)`` cut to ``limit`` characters: errors never echo a huge value."""
    try:
        text = repr(value)
    except Exception:  # noqa: BLE001 - a value whose repr fails: say what it is
        text = f"<{type(value).__name__}>"
    return cut(text, limit)


def cut(text: str, limit: int = 200) -> str:
    """``text`` (a path, a message) cut to ``limit`` characters, saying how long it was."""
    text = str(text)
    return text if len(text) <= limit else text[:limit] + f"... ({len(text)} characters)"


class UserError(ValueError):
    """Bad input from the user: a flag, a config value, a file. The message says what is wrong
    and what is allowed; scripts show it on one line, without a traceback, and exit 2."""


class DivergenceError(RuntimeError):
    """The simulation blew up (NaN/inf state, a speed beyond the physical bound, or a
    controller that returned a non-finite voltage); the message names the time (and the arm
    in a batch). Scripts show it on one line and exit 1."""


class TrainingError(RuntimeError):
    """A training run that ended without a result it may keep (no candidate passed its
    selection gate). Scripts show it on one line and exit 1, writing no checkpoint."""


class ExportError(RuntimeError):
    """Generated C that does not compile, a harness that fails or a C law off its Python law
    beyond the tolerance: a bug of the generator, not the user's. Scripts show it on one line
    and exit 1."""


class OutputError(RuntimeError):
    """A result could not be written completely (a full disk, a file-size limit, an encoder
    that did not finish, a video that does not decode). The message names the file; nothing
    partial was left under its name. Scripts show it on one line and exit 1."""
