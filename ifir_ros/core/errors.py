"""Exception tree of the package.

Every error caused by bad input names the offending field, so that a CLI can print one line
(``field: what is wrong``) and exit 2.
"""


class IfirError(Exception):
    """Base of all errors raised by ifir_ros."""


class InputError(IfirError, ValueError):
    """Bad input data, parameter or file. ``field`` names what is wrong (e.g. ``y[1234]``, ``order``)."""

    def __init__(self, field, message):
        self.field = str(field)
        self.message = str(message)
        super().__init__(f'{self.field}: {self.message}')


class SynthesisError(IfirError, RuntimeError):
    """The optimisation failed or no certified controller could be produced."""


class NotPassiveError(IfirError, ValueError):
    """A controller failed its passivity certificate where one is required."""
