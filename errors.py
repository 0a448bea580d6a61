"""The errors that end a command in one line (cli.py prints them as `error: ...` with a non-zero exit,
never a traceback). Every module may raise them; this one imports none of ours."""
import argparse


class UsageError(Exception):
    """Bad input from the user: reported as one line and a non-zero exit, never a traceback."""


class TrainingFault(Exception):
    """A run that cannot go on (a loss or parameter not finite, a checkpoint that cannot be written):
    one line and a non-zero exit, the last good checkpoint left as it was."""


def one_line(text: str) -> str:
    """An error's text as one line: newlines and other control characters escaped (text from a file
    or a dataset's metadata can hold them), so that an error never spans lines or fakes a traceback."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


class OneLineParser(argparse.ArgumentParser):
    """argparse whose own errors (a value that does not parse, an unknown flag) are one-line UsageErrors,
    reported as every other bad input is (cli.cli), not the whole usage text."""

    def error(self, message: str):
        raise UsageError(f"{self.prog}: {message} (--help lists the flags)")
