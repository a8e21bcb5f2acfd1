"""Settings remembered between sessions (QSettings), kept apart from the rig file
(INSTRUMENT_ANCHORS lesson 13: UI state is not configuration).

:class:`GuiSettings` wraps one injectable QSettings object with typed getters, so tests point
it at a temporary INI file instead of the user's settings.
"""

from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import QSettings, QStandardPaths

ORGANIZATION = "angvel"
APPLICATION = "angvel-gui"


def default_settings() -> QSettings:
    """The user's settings store (native format, organization ``angvel``)."""
    return QSettings(ORGANIZATION, APPLICATION)


def default_data_dir() -> Path:
    """Where recordings go by default: ``<Documents>/angvel-data`` (or ``~/angvel-data``)."""
    docs = QStandardPaths.writableLocation(QStandardPaths.StandardLocation.DocumentsLocation)
    return Path(docs or Path.home()) / "angvel-data"


class GuiSettings:
    """Typed access to ``store`` (a QSettings)."""

    def __init__(self, store: QSettings) -> None:
        self.store = store

    def text(self, key: str, default: str) -> str:
        """A string value."""
        v = self.store.value(key, default)
        return str(v) if v is not None else default

    def number(self, key: str, default: float) -> float:
        """A float value (the default if missing or not a number)."""
        try:
            return float(self.store.value(key, default))
        except (TypeError, ValueError):
            return default

    def integer(self, key: str, default: int) -> int:
        """An int value."""
        try:
            return int(float(self.store.value(key, default)))
        except (TypeError, ValueError):
            return default

    def flag(self, key: str, default: bool) -> bool:
        """A bool value (QSettings stores "true"/"false" in INI files)."""
        v = self.store.value(key, default)
        if isinstance(v, str):
            return v.lower() in ("1", "true", "yes")
        return bool(v)

    def raw(self, key: str) -> object:
        """The stored value as is (e.g. a QByteArray of window geometry), or None."""
        return self.store.value(key)

    def put(self, key: str, value: object) -> None:
        """Store a value."""
        self.store.setValue(key, value)

    def sync(self) -> None:
        """Write to disk now."""
        self.store.sync()
