"""The project's version, one number for the three commands, the robot's ``status`` and the wheel.

``VERSION`` must equal ``[project] version`` in ``pyproject.toml`` (a test holds them together);
``version()`` prefers the installed distribution's metadata, so a wheel reports what was built.
"""

from __future__ import annotations

DISTRIBUTION = "rhex-codesign"
VERSION = "0.1.0"


def version() -> str:
    """The installed ``rhex-codesign`` version, or ``VERSION`` when running from a bare checkout."""
    from importlib import metadata

    try:
        return metadata.version(DISTRIBUTION)
    except metadata.PackageNotFoundError:
        return VERSION
