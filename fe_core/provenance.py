"""Provenance of results: package versions and the code revision."""

from __future__ import annotations

import functools
import os
import platform
from collections.abc import Sequence
from pathlib import Path

__all__ = ["package_versions", "installed_versions", "code_revision", "MODEL_VERSION"]

#: Version of the healing model's numerics; part of every run key. Bump it whenever a change
#: alters simulated curves, so that stored runs are not mistaken for current ones.
#: 2: calibrated defaults (docs/CALIBRATION.md), Schur solves; 3: one tied node layer per pin
#: (``FixatorSettings.pin_tie_layers = "nearest_layer"``, docs/FE_CORE.md §10); 4: proportional
#: rates with bone diffusion, recalibrated (docs/CALIBRATION.md §3 row 23, docs/MODEL.md §12).
MODEL_VERSION = "4"

_PACKAGES = ("ratheal", "numpy", "scipy", "pypardiso", "mkl", "scikit-learn", "pandas")


@functools.cache
def _installed(names: tuple[str, ...], python: bool) -> tuple[tuple[str, str], ...]:
    # Imported here: importlib.metadata costs ~10 ms, and the query path needs only
    # MODEL_VERSION from this module.
    from importlib.metadata import PackageNotFoundError, version

    found = [("python", platform.python_version())] if python else []
    for name in names:
        try:
            found.append((name, version(name)))
        except PackageNotFoundError:
            continue
    return tuple(found)


def installed_versions(names: Sequence[str], *, python: bool = False) -> dict[str, str]:
    """Installed versions of the distributions ``names`` (those not installed are left out),
    preceded by ``"python"`` if ``python`` is True; looked up once a process.

    The one collector of versions: of results (:func:`package_versions`), run records and
    tables (``ratheal.training_data.provenance.library_versions``) and surrogate models.
    """
    return dict(_installed(tuple(names), python))


def package_versions() -> dict[str, str]:
    """Installed versions of ratheal and its numerical dependencies."""
    return installed_versions(_PACKAGES)


#: What counts as code for the revision: the four packages and the build file (git pathspecs).
_CODE_PATHS = ("fe_core", "training_data", "surrogate", "cli", "pyproject.toml")
#: Data folders inside the code folders: the shipped tables and models, which ``ratheal grid
#: run`` and ``ratheal retrain`` rewrite, do not make the code "dirty" (git pathspecs). The run
#: records live outside the code folders (``data/runs/``).
_DATA_PATHS = (":(exclude)training_data/data", ":(exclude)surrogate/models")


@functools.cache
def code_revision() -> str:
    """Git commit of the ratheal source tree ("+dirty" if its code is modified; new or changed
    tables and shipped models do not count), or $RATHEAL_REVISION, or "unknown"
    for an installed copy without git metadata."""
    # subprocess is imported here: the query path needs only MODEL_VERSION from this module.
    import subprocess

    if os.environ.get("RATHEAL_REVISION"):
        return os.environ["RATHEAL_REVISION"]
    root = Path(__file__).resolve().parents[1]
    try:
        rev = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True,
                             text=True, timeout=5, check=True).stdout.strip()
        return rev + ("+dirty" if code_is_modified(root) else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def code_is_modified(root: Path) -> bool:
    """Whether the git work tree at ``root`` has changes in the code (``_CODE_PATHS``: the
    folders fe_core, training_data, surrogate, cli and pyproject.toml), leaving out the data
    folders of ``_DATA_PATHS``; documentation and tests do not count.

    Raises
    ------
    subprocess.CalledProcessError
        If ``root`` is not a git work tree.
    """
    import subprocess

    changed = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--",
                              *_CODE_PATHS, *_DATA_PATHS],
                             capture_output=True, text=True, timeout=5, check=True).stdout
    return bool(changed.strip())
