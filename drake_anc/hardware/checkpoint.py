"""The controller's checkpoint: its adaptive states, and what a resume checks,
in one ``.npz`` written atomically, so a restarted controller resumes what it
learned: :func:`save_checkpoint`, :func:`load_checkpoint`,
:func:`check_matches` (the refusals on resume), :class:`CheckpointWriter`
(every ``checkpoint_every`` updates), :func:`scenario_digest`.

See docs/hardware.md, "The controller side" ("The checkpoint")."""

from __future__ import annotations

import hashlib
import io
import os
import time
from pathlib import Path
from typing import Dict

import numpy as np
from pydrake.common.yaml import yaml_dump_typed

from .errors import CheckpointError

__all__ = ["FORMAT", "CheckpointError", "CheckpointWriter", "check_matches", "load_checkpoint", "save_checkpoint",
           "scenario_digest"]

FORMAT = 1


def scenario_digest(scenario) -> str:
    """SHA-256 of the robot, trajectory and controller sections: what the
    controller's states depend on (not the duration, the log period, ...)."""
    text = "\n".join(yaml_dump_typed(part) + type(part).__name__
                     for part in (scenario.robot, scenario.trajectory, scenario.controller))
    return hashlib.sha256(text.encode()).hexdigest()


def save_checkpoint(path, data: Dict[str, object], fsync: bool = False) -> None:
    """Writes ``data`` (names to arrays or numbers or strings) atomically
    (module docstring)."""
    path = Path(path)
    buffer = io.BytesIO()
    np.savez(buffer, format=FORMAT, **data)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            f.write(buffer.getbuffer())
            if fsync:
                f.flush()
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def load_checkpoint(path) -> Dict[str, np.ndarray]:
    """The arrays of a checkpoint; raises :class:`CheckpointError` for a file
    that is not one."""
    try:
        with np.load(Path(path), allow_pickle=False) as f:
            data = {k: f[k] for k in f.files}
    except (OSError, ValueError) as e:
        raise CheckpointError(f"{path}: not a readable checkpoint ({e})") from None
    if int(data.get("format", -1)) != FORMAT:
        raise CheckpointError(f"{path}: checkpoint format {data.get('format')} is not {FORMAT}")
    return data


def check_matches(data, path, digest: str, period: float, num_joints: int):
    """``data`` (:func:`load_checkpoint`'s) if it is a checkpoint of this
    scenario's controller at this period on this arm.

    Raises:
        CheckpointError: of another scenario, rate or joint count."""
    if str(data["scenario_digest"]) != digest:
        raise CheckpointError(f"{path}: a checkpoint of another scenario (its robot, trajectory or controller "
                              f"section differs); pass --fresh to start afresh")
    if abs(float(data["period"]) - period) > 1e-12 or int(data["num_joints"]) != num_joints:
        raise CheckpointError(f"{path}: a checkpoint of a {1 / float(data['period']):g} Hz loop on "
                              f"{int(data['num_joints'])} joints, not {1 / period:g} Hz on {num_joints}")
    return data


class CheckpointWriter:
    """Writes the controller's checkpoint at ``path`` every ``every``
    updates (0: only when asked), keeping each write's wall time."""

    def __init__(self, path, every: int, fsync: bool = False):
        self.path, self.every, self.fsync = path, int(every), bool(fsync)
        self.seconds = []

    def due(self, updates: int) -> bool:
        return bool(self.path) and self.every > 0 and updates % self.every == 0

    def write(self, data: Dict[str, object]) -> None:
        start = time.monotonic()
        save_checkpoint(self.path, data, fsync=self.fsync)
        self.seconds.append(time.monotonic() - start)
