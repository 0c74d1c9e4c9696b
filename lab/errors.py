"""The error tree: every error a user can cause is a LabError with a one-line message."""


class LabError(Exception):
    """Root of the errors a user can cause (config, options, files, bus input)."""

    exit_code = 2  # the CLI's exit status: 2 for bad input; a failed run says 1


class ConfigError(LabError, ValueError):
    """A configuration file or option is invalid."""


class MessageError(LabError, ValueError):
    """A bus message or key is malformed: wrong size, bad header, bad JSON, unknown topic."""


class PluginError(LabError):
    """A controller or plant that cannot be found, imported or used as it is declared."""


class BusError(LabError):
    """The message bus cannot be opened or used as asked (endpoint, port, peer reply)."""


class NoHub(BusError):
    """Nothing answers where a run's hub would be: no run is going (as an operator's command
    that no daemon confirms, exit 1)."""

    exit_code = 1


def one_line(exc: BaseException) -> str:
    """``Type: first line of the message``: an exception someone else's code raised, named
    in one line."""
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__
