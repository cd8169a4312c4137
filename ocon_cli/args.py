"""What every package's ``cli`` module shares with the ``ocon`` entry point (``ocon_cli.main``).

It imports nothing of the project's packages, so any ``cli`` module can import it and ``ocon_cli.main`` can
import every ``cli`` module without a cycle. Options come from config dataclasses through
``ocon_env.config_args`` (a library module: the libraries' own ``python -m`` entry points use it too).
"""


class CLIError(Exception):
    """An error the user can fix; ``ocon`` prints it as one line and exits with code 2."""
