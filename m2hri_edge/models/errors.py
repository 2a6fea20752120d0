"""The model manager's errors; each message says what to do."""

from __future__ import annotations


class ModelError(Exception):
    """Base class of every model manager error; the message says what to do."""


class ManifestError(ModelError, ValueError):
    """The manifest is unreadable or an entry is invalid. The message names the file and the entry."""


class UnknownModelError(ModelError, LookupError):
    """A name that is neither in the manifest nor an existing path."""


class ModelNotInstalledError(ModelError, FileNotFoundError):
    """A manifest model that is not in the models directory; the message gives the install command."""


class ChecksumError(ModelError):
    """Content whose size or sha256 differs from the manifest; nothing is left under the final name."""


class InstallError(ModelError):
    """No source could provide a model; the message lists why each source failed."""


def install_command(name: str) -> str:
    """The shell command that installs ``name``."""
    return f"m2hri models install {name}"
