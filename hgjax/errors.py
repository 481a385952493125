"""The one error type a user sees: a clear line on stderr and exit code 2."""


class UserError(Exception):
    """Bad input from the user (a file, a field, an argument).

    The CLI prints `hgjax: <message>` on one line and exits with code 2, no traceback.
    Messages name the file and the field where there is one.
    """
