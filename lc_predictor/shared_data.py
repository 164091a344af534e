"""
Where the real data sets (``../shared`` beside the project) and the derived cache live.

Real NGSIM and CommonRoad data are never committed. Tools read them from the folder named by
``LC_PREDICTOR_SHARED`` (default: ``shared`` next to the project root) and write anything
derived from them into the git-ignored cache ``LC_PREDICTOR_CACHE`` (default: ``.cache`` in the
project root).
"""

from __future__ import annotations

import os
from pathlib import Path


def _project_root() -> Path:
    """Return the source checkout holding this package, else the current folder (installed)."""
    checkout = Path(__file__).resolve().parents[1]
    return checkout if (checkout / 'package.xml').exists() else Path.cwd()


PROJECT_ROOT = _project_root()


def shared_dir() -> Path:
    """Return the folder that holds the real data sets (it may not exist)."""
    env = os.environ.get('LC_PREDICTOR_SHARED')
    return Path(env) if env else PROJECT_ROOT.parent / 'shared'


def shared_file(*parts: str) -> Path:
    """Return a path inside the shared data folder (not checked for existence)."""
    return shared_dir().joinpath(*parts)


def cache_dir(*parts: str) -> Path:
    """Return (and create) a folder inside the git-ignored cache for derived data."""
    env = os.environ.get('LC_PREDICTOR_CACHE')
    root = Path(env) if env else PROJECT_ROOT / '.cache'
    path = root.joinpath(*parts)
    path.mkdir(parents=True, exist_ok=True)
    return path
