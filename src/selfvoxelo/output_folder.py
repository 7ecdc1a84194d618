"""Output folders checked before the work starts: a folder, writable, and holding no earlier results
unless the user says to replace them (`--overwrite`, which removes exactly what the command writes,
so that no stale sequence, run or event file mixes with the new ones)."""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from .errors import DataError


@dataclass(frozen=True)
class Outputs:
    """What a command writes into its folder: file patterns and sub-folders. `paired` maps a file
    pattern to the name its partner must have, for files that are outputs only beside a partner
    (a KITTI pose file `NN.txt` is ours only where `NN_tum.txt` is, so a user's `calib.txt` stays)."""

    command: str
    files: tuple[str, ...] = ()
    folders: tuple[str, ...] = ()
    paired: tuple[tuple[str, Callable[[str], str]], ...] = ()
    other_way: str = ""  # a way to go on besides --overwrite, named in the refusal

    def present(self, folder: Path) -> list[Path]:
        found = {p for pattern in self.files for p in folder.glob(pattern) if p.is_file()}
        found |= {folder / name for name in self.folders if (folder / name).exists()}
        for pattern, partner in self.paired:
            found |= {p for p in folder.glob(pattern) if p.is_file() and (folder / partner(p.name)).is_file()}
        return sorted(found)


ODOMETRY = Outputs(
    "odometry",
    files=("config.yaml", "timing.json", "metrics.json", "*_tum.txt", "*_trajectory.png"),
    paired=(("*.txt", lambda name: name[: -len(".txt")] + "_tum.txt"),),
)
BENCHMARK = Outputs("benchmark", files=("table.md", "results.json", "config.yaml"), folders=("plots", "runs"))
SUITE = Outputs("benchmark --suite", files=("table.md", "results.json"), folders=("conditions",))
ABLATION = Outputs("ablate", files=("table.md", "results.json", "epsilon.png"), folders=("runs",))
TRAINING = Outputs(
    "train", files=("config.yaml", "log.csv"), folders=("checkpoints", "tb"), other_way="--resume to continue it, or "
)


def writable_folder(folder: str | Path, option: str = "--out") -> Path:
    """`folder`, created if missing, or one line saying why it cannot hold the command's output."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise DataError(folder, f"is a file; {option} needs a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise DataError(folder, f"cannot create the {option} folder ({error.strerror or error})") from None
    try:  # os.access says yes to root on a read-only mount: write a file to be sure
        fd, probe = tempfile.mkstemp(prefix=".selfvoxelo-", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as error:
        raise DataError(folder, f"the {option} folder is not writable ({error.strerror or error})") from None
    return folder


def writable_file(path: str | Path, option: str = "--out") -> Path:
    """`path` as a file the command may write: its folder writable, and not itself a folder."""
    path = Path(path)
    if path.is_dir():
        raise DataError(path, f"is a folder; {option} names the file to write")
    writable_folder(path.parent if str(path.parent) else ".", option)
    return path


def prepare_output(folder: str | Path, outputs: Outputs, overwrite: bool) -> Path:
    """A writable `folder` with none of `outputs` in it: earlier results are refused in one line,
    or removed with `overwrite`. Run before any work, so that a fault costs nothing."""
    folder = writable_folder(folder)
    found = outputs.present(folder)
    if found and not overwrite:
        names = ", ".join(p.name for p in found[:3]) + (" ..." if len(found) > 3 else "")
        way = f"pass {outputs.other_way}--overwrite to replace them"
        raise DataError(folder, f"already holds results of `{outputs.command}` ({names}); {way}")
    for path in found:
        if path.is_dir():
            shutil.rmtree(path)
        else:
            path.unlink()
    return folder
