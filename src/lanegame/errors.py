"""The one exception type that reaches the user as a one-line message.

The CLI catches :class:`UserError`, prints ``lanegame: error: <message>`` on stderr and exits
with status 2, with no traceback. Messages name the file, the place (row, key, option) and the
problem, e.g. ``roads/x.toml: terrain row 3: unknown cell 'x' (use '.', '#' or a number)``.
"""


class UserError(Exception):
    """Bad input from the user: a file, an option or an output path."""
