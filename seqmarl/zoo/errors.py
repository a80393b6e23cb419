"""The error of the experiment layer: a mistake in the user's input, with its fix."""

from __future__ import annotations


class UsageError(ValueError):
    """A mistake in the user's input (env id, config, flags, storage...), with the fix in its message.

    The command line prints it in one line and exits with code 2.
    """
