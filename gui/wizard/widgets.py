"""Small widgets the wizard's pages share."""

from __future__ import annotations

from PySide6.QtWidgets import QLabel

_STYLE = {"info": "color: #333;", "ok": "color: #176b1d; font-weight: bold;", "error": "color: #b00020; font-weight: bold;"}


class MessageLabel(QLabel):
    """A one-line (wrapping) status message: info, ok (green) or error (red)."""

    def __init__(self, parent=None) -> None:
        super().__init__(parent)
        self.setWordWrap(True)
        self.kind = "info"

    @property
    def is_error(self) -> bool:
        """True while an error is shown."""
        return self.kind == "error" and bool(self.text())

    def _show(self, kind: str, text: str) -> None:
        self.kind = kind
        self.setStyleSheet(_STYLE[kind])
        self.setText(text)

    def info(self, text: str) -> None:
        """Show a neutral message."""
        self._show("info", text)

    def ok(self, text: str) -> None:
        """Show a success."""
        self._show("ok", text)

    def error(self, text: str) -> None:
        """Show an error."""
        self._show("error", text)

    def clear(self) -> None:
        """Show nothing."""
        self._show("info", "")
