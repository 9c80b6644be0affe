"""Exceptions raised by flowportrait.

Every error a user can cause (bad file, bad option, bad array) is a
:class:`FlowPortraitError`; the CLI prints its message on one line and exits
non-zero. Programming errors inside the package stay ordinary exceptions.
"""

from __future__ import annotations

__all__ = ["FlowPortraitError", "InputError", "MissingOptionalDependency"]


class FlowPortraitError(ValueError):
    """A problem with the user's input or options; the message names it."""


class InputError(FlowPortraitError):
    """A file, array or stream that cannot be used as given."""


class MissingOptionalDependency(FlowPortraitError, ImportError):
    """An optional dependency is needed for the requested feature."""

    def __init__(self, package: str, feature: str, extra: str | None = None):
        hint = f"pip install 'flowportrait[{extra}]'" if extra else f"pip install {package}"
        super().__init__(f"{feature} needs the optional package '{package}': {hint}")
        self.package = package
        self.feature = feature
