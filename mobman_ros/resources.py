"""Find the bundled config/ and bags/ without AMENT_PREFIX_PATH.

Looked up in order: the package itself (a wheel carries ``config/`` and
``bags/`` as ``mobman_ros/config`` and ``mobman_ros/bags``), the source tree
(an editable or in-place install), this Python's prefix (``share/mobman_ros``, where pip puts data files), the
install prefix the package itself sits in (colcon's ``install/mobman_ros``),
then any ament prefix that happens to be set.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

PACKAGE = "mobman_ros"


def share_dirs() -> list[Path]:
    """Candidate roots holding ``config/`` and ``bags/``, most specific first."""
    here = Path(__file__).resolve()
    roots = [here.parent, here.parent.parent, Path(sys.prefix) / "share" / PACKAGE]
    # an installed package: <prefix>/lib/pythonX.Y/site-packages/mobman_ros/resources.py
    if len(here.parents) > 4:
        roots.append(here.parents[4] / "share" / PACKAGE)
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            roots.append(Path(prefix) / "share" / PACKAGE)
    return roots


def resource(kind: str, name: str) -> Path:
    """Path of a bundled file, e.g. ``resource("config", "quarter_car_two_link.yaml")``.

    Raises
    ------
    FileNotFoundError
        Naming every place searched.
    """
    tried = []
    for root in share_dirs():
        path = root / kind / name
        if path.is_file():
            return path
        tried.append(str(path))
    raise FileNotFoundError(f"bundled {kind}/{name} not found; searched: {', '.join(tried)}")


def model_file(value: str | os.PathLike) -> Path:
    """A model file given as a path, or as the name of a bundled config (``ur5e_husky.yaml`` or ``ur5e_husky``).

    A path that exists wins; anything else is looked up among the bundled configs. Where neither exists, the
    path is returned as given, so the reader's own error names it.
    """
    path = Path(value)
    if path.is_file() or path.parent != Path("."):
        return path
    for name in (path.name, path.name + ".yaml"):
        try:
            return resource("config", name)
        except FileNotFoundError:
            continue
    return path
