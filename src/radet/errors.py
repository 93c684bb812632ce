"""Errors that are the user's to fix (bad configuration): entry points report them in one line."""


class ConfigError(ValueError):
    """A configuration value that cannot work; the message names the key and says what to do."""
