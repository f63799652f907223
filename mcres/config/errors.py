"""The one error type of bad input: it names the field and the problem (exit code 2)."""


class ConfigError(ValueError):
    """A config or command-line value that mcres cannot use; ``field`` names where it is."""

    def __init__(self, field: str, problem: str):
        self.field = field
        self.problem = problem
        super().__init__(f"{field}: {problem}" if field else problem)


def parse_ids(text: str, field: str) -> list[int]:
    """UAV ids from a comma-separated list (``--fail 3,17``, a ``--fail-file`` line, the
    ids of ``--then T:IDS``); empty items are skipped. ConfigError naming ``field`` for an
    item that is not a whole number. Ranges and repeats are the caller's to judge."""
    ids = []
    for token in (t.strip() for t in text.split(",")):
        if not token:
            continue
        try:
            ids.append(int(token))
        except ValueError:
            raise ConfigError(field, f"{token!r} is not a UAV id (a whole number)") from None
    return ids
