"""Run folders that never lie: a run is written beside its folder and takes its place only when done.

``swarmshape run --out R`` writes into ``R.partial`` (beside ``R``, so the last step is a rename on
one file system). When the run completed, ``R.partial`` replaces ``R`` whole: no file of an older run
survives in ``R`` (a streamed ``trajectories.h5`` beside an in-memory run's ``.npz`` would otherwise be
read as the new run). When it did not (interrupted, failed, killed), ``R`` is left exactly as it was
and the run so far stays in ``R.partial``, its ``summary.json`` saying ``completed: false`` and why;
only when ``R`` held no run before does the partial run take its place. A ``SIGKILL`` cannot be
caught: it leaves ``R`` untouched and ``R.partial`` as far as it got.

The swap is two renames, ``R → R.old`` then ``R.partial → R``, then ``R.old`` is removed: a crash
between them leaves the previous run whole in ``R.old``.
"""

from __future__ import annotations

import shutil
from pathlib import Path

__all__ = ["PARTIAL_SUFFIX", "staging_folder", "publish", "holds_a_run"]

PARTIAL_SUFFIX = ".partial"
_OLD_SUFFIX = ".old"


def staging_folder(out: Path) -> Path:
    """The empty folder beside ``out`` that a run into ``out`` writes to (an older one of the same name,
    left by an interrupted run, is removed first). Raises ``OSError`` when ``out`` is not a folder."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(f"{out} is a file, not a run folder")
    staging = out.with_name(out.name + PARTIAL_SUFFIX)
    if staging.exists():
        _remove(staging)
    staging.mkdir(parents=True)
    return staging


def holds_a_run(folder: Path) -> bool:
    """Whether ``folder`` exists and holds anything (a previous run, or files a run must not mix with)."""
    folder = Path(folder)
    return folder.is_dir() and any(folder.iterdir())


def publish(staging: Path, out: Path, completed: bool) -> Path:
    """Put a finished write of ``staging`` in place: ``out`` replaced by it when ``completed`` or when
    ``out`` held no run; otherwise ``out`` untouched and the run left in ``staging``. Returns where
    the run now is."""
    staging, out = Path(staging), Path(out)
    if not completed and holds_a_run(out):
        return staging
    if out.exists():
        old = out.with_name(out.name + _OLD_SUFFIX)
        if old.exists():
            _remove(old)
        out.rename(old)
        staging.rename(out)
        _remove(old)
    else:
        staging.rename(out)
    return out


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    else:
        path.unlink()
