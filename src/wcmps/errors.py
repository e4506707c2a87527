"""Errors that the command line reports as one line and a non-zero exit code."""


class WcmpsError(Exception):
    """Base class; ``exit_code`` is what the CLI returns."""

    exit_code = 1


class CaseError(WcmpsError):
    """Bad input: names the file, the key and what was expected (exit code 2)."""

    exit_code = 2

    def __init__(self, file: str, key: str | None, expected: str):
        self.file, self.key, self.expected = file, key, expected
        where = f"key '{key}': " if key else ""
        super().__init__(_one_line(f"{file}: {where}{expected}"))


def _one_line(text: str) -> str:
    """Control characters (a newline in a quoted TOML key, a file name) escaped: the report
    stays one line."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


class BlowUp(WcmpsError):
    """The run became non-physical (NaN, particles escaping, speed above c0)."""

    exit_code = 3
