"""The one error of the matrix package: bad input, reported as one `error:` line."""

from __future__ import annotations


class MatrixError(ValueError):
    """A matrix file, an axis value, a controller or a --set that cannot be used; the
    message names the file (or option) and the key and says how to fix it."""
