"""Error classes. Each maps to one exit code of the CLI and carries one clear sentence."""


class DemError(Exception):
    """Base of every error demdeck raises on purpose."""

    exit_code = 1


class SceneError(DemError):
    """A scene value is missing, misspelt or out of its allowed range."""

    exit_code = 2

    def __init__(self, message: str):
        # one line, whatever the scene held: a key or value quoted in the message may carry line breaks
        super().__init__("".join(c if c.isprintable() or c == " " else repr(c)[1:-1] for c in str(message)))


class UnsupportedFeature(DemError):
    """The chosen backend cannot express something the scene asks for."""

    exit_code = 3


class RenderError(DemError):
    """A deck could not be rendered (a template bug or an unsafe value)."""

    exit_code = 4


class EngineNotFound(DemError):
    """The engine binary or module is not installed."""

    exit_code = 5


class EngineFailed(DemError):
    """The engine started but did not finish cleanly."""

    exit_code = 6


class ParseError(DemError):
    """An engine output file is malformed; names the file and, where known, the line."""

    exit_code = 7

    def __init__(self, path, message, line=None):
        self.path = str(path)
        self.line = line
        self.message = message
        where = f"{self.path}:{line}" if line is not None else self.path
        super().__init__(f"{where}: {message}")

    def __reduce__(self):  # the same error out of a worker process (pickling passes only `args` by default)
        return type(self), (self.path, self.message, self.line)


class StudyError(DemError):
    """A study file or study directory is malformed, or a case in it is invalid."""

    exit_code = 2


class ExecutorError(DemError):
    """The executor cannot run here (sbatch missing, a submission refused)."""

    exit_code = 5
