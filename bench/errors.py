"""Exception types of the harness. Each carries a message a user can act on: the CLI prints it as
one line and exits non-zero."""


class BenchError(Exception):
    """Base class of every user-facing error of fastslam-bench."""


class SceneError(BenchError):
    """A scene file is missing, malformed or inconsistent."""


class DatasetError(BenchError):
    """A dataset file or log cannot be read or is inconsistent."""


class ConfigError(BenchError):
    """A command-line option, sensor profile, noise model or suite is malformed."""


def located(path, field: str | None, message: str) -> str:
    """Format ``path: field: message`` (the one-line error shape used everywhere)."""
    where = str(path)
    if field:
        where += f": {field}"
    return f"{where}: {message}"
