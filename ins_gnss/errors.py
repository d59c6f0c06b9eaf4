"""The one exception type for bad user input; the CLI turns it into one line and exit status 2."""


class InputError(ValueError):
    """Bad input: the message names the file, row or key and what is wrong with it."""
