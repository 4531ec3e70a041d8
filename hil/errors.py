"""The errors `wsp` reports as one line `error: ...` with exit status 2.

`UserError` is a problem with what the user gave (an argument, a file, a trace, the
host's buses) that the code raising it has already put into words: the message names
what is wrong and how to fix it, and no traceback follows (`wsp --debug` shows one).
The CLI treats the plant's `PlantInputError`, every other `ValueError` and `OSError`
the same way.
"""


class UserError(Exception):
    """A problem with the user's input, reported without a traceback."""
