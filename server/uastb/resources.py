"""Where the bundled data lives: the browser HCI (web/), the scenarios (scenarios/) and the route
library (xml_routes/).

In the repository they stay at its top level. A wheel carries copies of the three folders as
package data under ``uastb/_data/`` (setup.py's build_py adds them), found here through
``importlib.resources``. An editable install or a source checkout has no ``_data``: the folders
are read at the top of the checkout, so edits show without a rebuild.
"""

from __future__ import annotations

import atexit
import contextlib
import functools
from importlib import resources
from pathlib import Path
from typing import Literal

DataDir = Literal["web", "scenarios", "xml_routes"]
DATA_DIRS: tuple[DataDir, ...] = ("web", "scenarios", "xml_routes")
"""The top-level folders of the repository that a wheel ships as uastb/_data/<name>."""

PACKAGE_DATA = "_data"
"""The folder inside the uastb package that holds the wheel's copies."""

_SOURCE_ROOT = Path(__file__).resolve().parents[2]
"""The checkout's top level when uastb is imported from server/uastb (editable or source)."""

_extracted = contextlib.ExitStack()
atexit.register(_extracted.close)


@functools.cache
def data_dir(name: DataDir) -> Path:
    """The folder ``name`` (web, scenarios or xml_routes) as a path on disk.

    The wheel's package data first, then the top level of the source checkout. Raises
    FileNotFoundError (naming both places) when neither has it."""
    if name not in DATA_DIRS:
        raise ValueError(f"unknown data folder {name!r} (one of {', '.join(DATA_DIRS)})")
    bundled = resources.files("uastb").joinpath(PACKAGE_DATA, name)
    if bundled.is_dir():
        if isinstance(bundled, Path):
            return bundled
        # a zipped install: the folder is extracted once, kept until the interpreter exits
        return Path(_extracted.enter_context(resources.as_file(bundled)))
    source = _SOURCE_ROOT / name
    if source.is_dir():
        return source
    raise FileNotFoundError(
        f"uastb's {name}/ folder is missing: neither the package data uastb/{PACKAGE_DATA}/{name}"
        f" nor {source} exists (reinstall the uastb wheel, or run from the repository)"
    )


def web_dir() -> Path:
    """The static HCI: pages (*.html), js/, css/, img/, vendor/."""
    return data_dir("web")


def scenarios_dir() -> Path:
    """The bundled scenarios (<name>.xml) and scenario.xsd."""
    return data_dir("scenarios")


def routes_dir() -> Path:
    """The bundled route library (xml_routes/*.xml) and route.xsd."""
    return data_dir("xml_routes")


def bundled_scenario(ref: str | Path) -> Path | None:
    """The bundled scenario file that ``ref`` names, or None.

    ``ref`` is a scenario name (``kabul``), a file name (``kabul.xml``) or the path a user types
    in the repository (``scenarios/kabul.xml``): so the README's commands also work from a wheel
    in any directory. Anything else (absolute paths, other folders) is not a bundled name."""
    p = Path(ref)
    if p.is_absolute() or ".." in p.parts:
        return None
    parts = p.parts
    if len(parts) == 2 and parts[0] == "scenarios":
        parts = parts[1:]
    if len(parts) != 1:
        return None
    name = parts[0] if parts[0].endswith(".xml") else f"{parts[0]}.xml"
    try:
        candidate = scenarios_dir() / name
    except FileNotFoundError:
        return None
    return candidate if candidate.is_file() else None
