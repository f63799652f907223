"""The one error type of bad input: it names the field and the problem (exit code 2)."""


class ConfigError(ValueError):
    """A config or command-line value that mcres cannot use; ``field`` names where it is."""

    def __init__(self, field: str, problem: str):
        self.field = field
        self.problem = problem
        super().__init__(f"{field}: {problem}" if field else problem)
