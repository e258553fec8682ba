"""Where a campaign writes: each run's folder inside ``--out``, the guard that keeps every path inside it, the
run folders found again (for a rebuilt summary and for ``--overwrite``), and what ``--overwrite`` removes."""

from __future__ import annotations

import contextlib
import json
from pathlib import Path

from bench.errors import BenchError

#: What a campaign writes: at the top of its folder, and in each run folder.
CAMPAIGN_FILES = ("summary.json", "summary.md", "report.html")
RUN_FILES = ("meta.json", "signals.csv", "can.rec", "can.log", "can.asc", "can.blf", "run.mf4", "replay.csv")


def run_dir_for(out: Path, test: str, controller: str, preset: str, repeat: int, repeats: int) -> Path:
    """``out/TEST/CONTROLLER/PRESET[/repN]``: each name one folder, the whole inside ``out`` (:func:`inside`).

    :raises BenchError: a name that is no single folder name, or a folder that would lie outside ``out``.
    """
    for name in (test, controller, preset):
        if name in ("", ".", "..") or Path(name).name != name or "\\" in name or "\0" in name:
            raise BenchError(f"{name!r} cannot name a run folder (one folder name, not a path)")
    path = out / test / controller / preset
    return inside(out, path / f"rep{repeat}" if repeats > 1 else path)


def inside(out: Path, path: Path) -> Path:
    """``path`` if it lies strictly inside ``out`` once both are resolved (``..``, symlinks): the one guard on
    where a campaign writes and what ``--overwrite`` removes.

    :raises BenchError: naming both.
    """
    try:
        resolved, root = path.resolve(), out.resolve()
    except (OSError, ValueError) as error:  # a symlink loop, a name the file system cannot encode
        raise BenchError(f"{path}: cannot be a folder of {out} ({error})") from None
    if resolved == root or not resolved.is_relative_to(root):
        raise BenchError(
            f"{path}: lies outside {out} (resolved: {resolved}); a campaign writes only inside its --out"
        )
    return path


def lies_inside(out: Path, path: Path) -> bool:
    """:func:`inside` as a question."""
    try:
        inside(out, path)
    except BenchError:
        return False
    return True


def earlier_results(out: Path) -> str:
    """What says ``out`` already holds a campaign's results (empty if nothing does)."""
    if not out.is_dir():
        return ""
    summary = out / "summary.json"
    if summary.is_file():
        try:
            return f"campaign {json.loads(summary.read_text(encoding='utf-8'))['campaign']}"
        except (ValueError, KeyError, TypeError):
            return "summary.json"
    runs = run_folders(out)
    return f"{len(runs)} run folder{'s' if len(runs) != 1 else ''}" if runs else ""


def run_folders(out: Path) -> list[Path]:
    """The run folders under ``out``: each holds a run's meta.json and sits where that run's folder goes
    (``TEST/CONTROLLER/PRESET`` or ``.../repN``, as the meta.json names them), inside ``out``."""
    folders = []
    for path in sorted(out.rglob("meta.json")):
        try:
            meta = json.loads(path.read_text(encoding="utf-8"))
            names = (
                meta["campaign"],
                meta["test"]["name"],
                meta["controller"]["name"],
                meta["preset"]["name"],
            )
            repeat = int(meta.get("repeat", 1))
        except (OSError, ValueError, KeyError, TypeError):
            continue
        folder = path.parent
        if not all(isinstance(name, str) for name in names):
            continue
        try:
            expected = {run_dir_for(out, *names[1:], repeat, repeats) for repeats in (1, 2)}
        except BenchError:
            continue
        if folder in expected:
            folders.append(folder)
    return folders


def remove_results(out: Path) -> None:
    """Remove an earlier campaign's files from ``out`` (--overwrite): its summary, report and figures, and in
    each run folder :func:`run_folders` recognises its run's files, then those folders if left empty; nothing
    else. Each file removed is an entry of a folder that lies inside ``out`` (a symlink is removed, never its
    target)."""
    for name in CAMPAIGN_FILES:
        (out / name).unlink(missing_ok=True)
    figures = out / "figures"
    if figures.is_dir() and lies_inside(out, figures):
        for figure in (path for pattern in ("*.png", "*.svg", "*.pdf") for path in figures.glob(pattern)):
            figure.unlink()
        with contextlib.suppress(OSError):
            figures.rmdir()  # if empty
    for folder in run_folders(out):  # each resolves inside out
        for name in RUN_FILES:
            (folder / name).unlink(missing_ok=True)
        for emptied in (folder, *folder.parents):  # the run folder and its parents up to out, while empty
            if emptied == out or any(emptied.iterdir()):
                break
            emptied.rmdir()
