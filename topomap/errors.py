"""Errors for bad input: each names the file, topic, field or value to fix."""

from __future__ import annotations

from pathlib import Path


class TopomapError(Exception):
    """Base of every error caused by the user's input (the CLI reports these in one line)."""


class ConfigError(TopomapError):
    """A configuration value is invalid or inconsistent."""


class RobotConfigError(ConfigError):
    """A robot YAML file is invalid; the message names the file, the field and the value."""

    def __init__(self, path: Path | None, field: str, problem: str) -> None:
        where = f"{path}: " if path is not None else ""
        super().__init__(f"{where}{field}: {problem}")
        self.path = path
        self.field = field


class RecordingError(TopomapError):
    """A robot recording cannot be read or lacks what the ingest needs."""

    def __init__(self, path: Path, problem: str) -> None:
        super().__init__(f"{path}: {problem}")
        self.path = path


class StoreError(TopomapError):
    """The map store is missing, of another schema version, or asked for something absent."""


class ImportFolderError(TopomapError):
    """A map folder in the reference release's layout is malformed."""

    def __init__(self, path: Path, problem: str) -> None:
        super().__init__(f"{path}: {problem}")
        self.path = path


class CheckpointError(TopomapError):
    """A model checkpoint folder is missing files, of another version, or has mismatched keys."""


class MapInputError(TopomapError):
    """Poses given to map building are malformed; the message names the field and the value."""


class ImageDecodeError(TopomapError):
    """Image bytes or an image message cannot be decoded.

    Raised by :mod:`topomap.codec` and :mod:`topomap.ingest.images`; callers add the file, topic
    or camera to the message.
    """
