"""The files that ship inside the package: templates, static files, migrations, alembic.ini.

They live at the top of the repository (``templates/``, ``static/``, ``migrations/``,
``alembic.ini``); ``app/_resources`` holds symbolic links to them, which the wheel build follows,
so the same ``importlib.resources`` lookup finds them in a source checkout, an editable install
and an installed wheel alike.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

RESOURCE_NAMES = frozenset({"templates", "static", "migrations", "alembic.ini"})


def resource_path(name: str) -> Path:
    """The on-disk path of one shipped resource (a directory, or ``alembic.ini``).

    Jinja2, StaticFiles and Alembic read real files, so a package imported from a zip archive
    (which importlib.resources could still read) is refused with a message.
    """
    if name not in RESOURCE_NAMES:
        raise ValueError(f"unknown resource {name!r} (one of {', '.join(sorted(RESOURCE_NAMES))})")
    traversable = files("app").joinpath("_resources", name)
    if not isinstance(traversable, Path):
        raise RuntimeError(
            f"MotionScribe's {name} are inside {traversable}, not on disk: install the package "
            "as files (pip install motionscribe-*.whl), not as a zip archive"
        )
    return traversable
