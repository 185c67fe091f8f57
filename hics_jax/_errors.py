"""Errors that the CLI turns into a one-line message and exit status 2."""

from __future__ import annotations


class InputError(ValueError):
    """Bad user input: a config, track, trace, option or parameter set.

    The message is one line and names the offending key, segment or option. The CLI prints it
    as ``hics: error: <message>`` and exits with status 2; it never shows a traceback.

    Example:
        >>> from hics_jax import InputError, simulate, load_setup
        >>> try:
        ...     simulate(load_setup("bs19-passive"), seeds=0)
        ... except InputError as err:
        ...     print(err)
        seeds: must be >= 1, got 0
    """

    def __init__(self, message: str):
        # Keep it to one line whatever the caller passed in.
        super().__init__(" ".join(str(message).split()))


class ConfigError(InputError):
    """A setup, vehicle, study or track file that cannot be used as written.

    Example:
        >>> import hics_jax
        >>> try:
        ...     hics_jax.load_setup("bs19-typo")
        ... except hics_jax.ConfigError as err:
        ...     print(str(err)[:29])
        unknown setup 'bs19-typo': gi
    """
