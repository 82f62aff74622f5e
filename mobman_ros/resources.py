"""Find the bundled config/ and bags/ without AMENT_PREFIX_PATH.

Looked up in order: the source tree (an editable or in-place install), this
Python's prefix (``share/mobman_ros``, where pip and colcon put data files),
then any ament prefix that happens to be set.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

PACKAGE = "mobman_ros"


def share_dirs() -> list[Path]:
    """Candidate roots holding ``config/`` and ``bags/``, most specific first."""
    roots = [Path(__file__).resolve().parent.parent, Path(sys.prefix) / "share" / PACKAGE]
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
