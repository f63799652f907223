"""The totals of an unfinished run, saved atomically beside its run folder, to resume from."""

from __future__ import annotations

import json
from pathlib import Path

from ..config import Config, ConfigError
from ..util.files import atomic_write
from .accumulator import Point, load_accumulators, save_accumulators


class Checkpoint:
    """The totals of an unfinished run, saved atomically, with what they were made from."""

    def __init__(self, path: Path, config: Config, chunk_size: int):
        self.path = Path(path)
        made_from = {"config": config.model_dump(mode="json"), "chunk_size": chunk_size}
        self.fingerprint = json.dumps(made_from, sort_keys=True)

    def save(self, points: list[Point]) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(self.path, lambda tmp: save_accumulators(tmp, points,
                                                               fingerprint=self.fingerprint))

    def load(self) -> list[Point] | None:
        """The saved totals, or None when there is no checkpoint to resume."""
        if not self.path.is_file():
            return None
        try:
            points, fingerprint = load_accumulators(self.path, with_fingerprint=True)
        except (OSError, ValueError, KeyError) as err:
            raise ConfigError("--resume", f"cannot read the checkpoint {self.path}: {err}") from None
        if fingerprint != self.fingerprint:
            raise ConfigError("--resume", f"the checkpoint {self.path} was made with another "
                              "config, seed, trial count or chunk size")
        return points


def checkpoint_path(out_dir: Path) -> Path:
    """Where ``mcres run`` keeps the checkpoint of the run folder ``out_dir``."""
    out_dir = Path(out_dir)
    return out_dir.parent / f".{out_dir.name}.checkpoint.npz"
