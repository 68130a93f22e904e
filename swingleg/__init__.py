"""The one command: ``swingleg SUBCOMMAND [OPTIONS]`` (see :mod:`swingleg.main`).

Each subcommand is one of the ``python -m`` entry points, which keep working; this
package sits above every other (the import contract in ``pyproject.toml``).
"""

from symbolic.version import __version__  # noqa: F401
