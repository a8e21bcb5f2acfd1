"""The log panel: Python logging records shown in the window.

:class:`BufferedLogHandler` may be called from any thread (DAQ, worker, recorder); it only
formats the record into a bounded deque under a lock — no Qt call, no signal per record, so a
burst of warnings cannot flood the event loop. The panel's :meth:`LogPanel.render` (called by
the window's display timer) moves what is queued into a QPlainTextEdit that keeps at most
:data:`MAX_LINES` lines.
"""

from __future__ import annotations

import logging
import threading
from collections import deque

from PySide6.QtWidgets import QPlainTextEdit, QVBoxLayout, QWidget

#: Lines the panel keeps.
MAX_LINES = 2000
#: Records queued between two renders at most (older ones are counted and dropped).
MAX_PENDING = 500


class BufferedLogHandler(logging.Handler):
    """A thread-safe logging handler that queues formatted lines for the panel."""

    def __init__(self, level: int = logging.INFO) -> None:
        super().__init__(level)
        self.setFormatter(logging.Formatter("%(asctime)s %(levelname)-7s %(name)s: %(message)s", "%H:%M:%S"))
        self._lines: deque[str] = deque(maxlen=MAX_PENDING)
        self._mutex = threading.Lock()
        self.dropped = 0

    def emit(self, record: logging.LogRecord) -> None:
        """Queue one formatted record (never raises)."""
        try:
            line = self.format(record).splitlines()[0] if record.exc_info else self.format(record)
        except Exception:  # a bad record must not break the caller's thread
            return
        with self._mutex:
            if len(self._lines) == self._lines.maxlen:
                self.dropped += 1
            self._lines.append(line)

    def take(self) -> tuple[list[str], int]:
        """Everything queued, and how many records were dropped since the last call."""
        with self._mutex:
            lines = list(self._lines)
            self._lines.clear()
            dropped, self.dropped = self.dropped, 0
        return lines, dropped


class LogPanel(QWidget):
    """Shows the records of ``handler`` (bounded to :data:`MAX_LINES` lines)."""

    def __init__(self, handler: BufferedLogHandler, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.handler = handler
        self.text = QPlainTextEdit()
        self.text.setReadOnly(True)
        self.text.setMaximumBlockCount(MAX_LINES)
        self.text.setLineWrapMode(QPlainTextEdit.LineWrapMode.NoWrap)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(self.text)

    def render(self) -> bool:
        """Append what was logged since the last call; True if anything was."""
        lines, dropped = self.handler.take()
        if dropped:
            lines.insert(0, f"... {dropped} log records not shown (too many at once)")
        if not lines:
            return False
        self.text.appendPlainText("\n".join(lines))
        return True

    def contents(self) -> str:
        """The text shown (for tests)."""
        return self.text.toPlainText()
