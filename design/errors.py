"""Error types shared by all stages.

``InputError`` is bad user input: the CLI prints its one-line message and exits 2.
``DesignError`` is a design that cannot be produced (a solver failed, an answer is
inaccurate, a certificate does not hold): also exit 2, never a silent artifact.
"""


class InputError(Exception):
    """Bad input: names the file, the field and the problem in one line."""

    def __init__(self, file, field, problem):
        self.file, self.field, self.problem = str(file), field, problem
        super().__init__(f"{self.file}: {field}: {problem}")


class DesignError(Exception):
    """A stage could not produce a correct design (solver failure, failed certificate, ...)."""


class NotApplicable(DesignError):
    """The method does not apply to this scenario (e.g. micro-orbiting for C1/C4)."""
