"""The version of swingleg, read at run time from its one definition.

The version is defined once, as ``version`` in ``pyproject.toml``.  In a source tree (the
package imported from a checkout, e.g. with ``PYTHONPATH``) it is read from the
``pyproject.toml`` beside the packages, so a checkout reports its own version; in an
installed copy it comes from the installed distribution's metadata
(``importlib.metadata.version("swingleg")``).  It is exposed as ``symbolic.__version__``
and ``linsys.__version__``.
"""

from __future__ import annotations

import importlib.metadata
import tomllib
from pathlib import Path

DISTRIBUTION = "swingleg"


def _source_tree_project() -> dict | None:
    """The ``[project]`` table of the ``pyproject.toml`` beside the packages, if it is swingleg's."""
    pyproject = Path(__file__).resolve().parent.parent / "pyproject.toml"
    try:
        project = tomllib.loads(pyproject.read_text(encoding="utf-8")).get("project", {})
    except (OSError, tomllib.TOMLDecodeError):
        return None
    if project.get("name") != DISTRIBUTION or not isinstance(project.get("version"), str):
        return None
    return project


def _source_tree_version() -> str | None:
    project = _source_tree_project()
    return None if project is None else project["version"]


def project_metadata() -> dict:
    """swingleg's ``version``, ``author`` and ``license``, from the same place as the version:
    the source tree's ``pyproject.toml``, else the installed distribution's metadata."""
    project = _source_tree_project()
    if project is not None:
        return {
            "version": project["version"],
            "author": ", ".join(a["name"] for a in project.get("authors", [])),
            "license": project["license"]["text"],
        }
    meta = importlib.metadata.metadata(DISTRIBUTION)
    return {
        "version": meta["Version"],
        "author": meta.get("Author") or meta.get("Author-email", ""),
        "license": meta.get("License-Expression") or meta.get("License", ""),
    }


def package_version() -> str:
    """The version of swingleg: the source tree's ``pyproject.toml``, else the installed metadata.

    Raises
    ------
    importlib.metadata.PackageNotFoundError
        Neither a source tree nor an installed distribution of swingleg was found.
    """
    version = _source_tree_version()
    if version is not None:
        return version
    return importlib.metadata.version(DISTRIBUTION)


__version__ = package_version()
