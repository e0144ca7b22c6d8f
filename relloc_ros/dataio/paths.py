"""Where the package's data files (config, launch) are, installed or in a source tree.

``get_package_share_directory`` finds them in a colcon install; a pip editable install
(``pip install -e .``) installs no data files, so the source tree next to the package is the
fallback.
"""
from __future__ import annotations

from pathlib import Path

PACKAGE = 'relloc_ros'


def share_file(relative: str) -> Path:
    """Return the path of a data file such as ``config/estimator.yaml``.

    Raises:
        FileNotFoundError: the file is neither in the package's share directory nor in the
            source tree.
    """
    candidates = []
    try:
        from ament_index_python.packages import (get_package_share_directory,
                                                 PackageNotFoundError)
        try:
            candidates.append(Path(get_package_share_directory(PACKAGE)) / relative)
        except (PackageNotFoundError, OSError):  # OSError: AMENT_PREFIX_PATH not set
            pass
    except ImportError:
        pass
    candidates.append(Path(__file__).resolve().parents[2] / relative)
    for path in candidates:
        if path.is_file():
            return path
    raise FileNotFoundError(f'{relative} not found in: ' + ', '.join(str(c) for c in candidates))
