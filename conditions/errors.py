"""Errors raised by the pure model code; the CLI reports them as one sentence."""


class ParameterError(ValueError):
    """A model parameter is missing, of the wrong type or out of range; the message names it."""
