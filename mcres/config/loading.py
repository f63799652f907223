"""Reading a config: YAML text or a file, validated against :mod:`mcres.config.schema`."""

from __future__ import annotations

from pathlib import Path

import yaml
from pydantic import ValidationError

from .errors import ConfigError
from .schema import Config, _as_config_error


def _reject_tags(text: str, source: str) -> None:
    # safe_load already refuses Python objects; explicit tags of any kind are refused too, so a
    # config means what it looks like.
    for event in yaml.parse(text):
        tag = getattr(event, "tag", None)
        if tag is not None:
            mark = event.start_mark
            raise ConfigError(source, f"YAML tags are not allowed ({tag} at line {mark.line + 1})")


def parse_config(text: str, name: str = "run", source: str = "config",
                 folder: str | Path | None = None) -> Config:
    """Validate YAML ``text``; ``name`` is the run name used when the file gives none;
    ``folder`` is where relative paths in it (``area.geojson``) start (default: the current
    directory)."""
    try:
        _reject_tags(text, source)
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(err, "problem", None) or str(err)
        raise ConfigError(source, f"YAML syntax error{where}: {problem}") from None
    if data is None:
        raise ConfigError(source, "the file is empty")
    if not isinstance(data, dict):
        raise ConfigError(source, f"expected a mapping of keys, got {type(data).__name__}")
    data.setdefault("name", name)
    try:
        return Config.model_validate(
            data, context={"folder": Path(folder) if folder is not None else None})
    except ValidationError as err:
        raise _as_config_error(err) from None


def load_config(path: str | Path) -> Config:
    """Read and validate a YAML config file; the run name defaults to the file's stem."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise ConfigError(str(path), "no such file") from None
    except IsADirectoryError:
        raise ConfigError(str(path), "is a directory, not a config file") from None
    except OSError as err:
        raise ConfigError(str(path), f"cannot be read ({err.strerror})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ConfigError(str(path), f"is not UTF-8 text (byte {err.start})") from None
    return parse_config(text, name=path.stem, source=str(path), folder=path.parent)
