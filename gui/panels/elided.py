"""A label that never cuts text off unseen: it wraps at spaces into a fixed number of lines and
ends the last one with "…" when the text does not fit, showing the whole text as its tooltip.

Its height is fixed (``lines`` text lines) and its width is whatever the layout gives it, so a
text change never re-lays out the window (which would repaint every plot).
"""

from __future__ import annotations

from PySide6.QtCore import QSize, Qt
from PySide6.QtGui import QColor, QFontMetrics, QPainter, QPaintEvent, QResizeEvent
from PySide6.QtWidgets import QSizePolicy, QWidget

from angvel.instrument.errors import ParameterError

#: Kept on one line by :meth:`ElidedLabel.setText` (wrapping happens only at plain spaces).
NBSP = "\u00a0"
#: The small font's size, relative to the widget's.
SMALL = 0.85
#: The note's colour.
NOTE_COLOUR = "#57606a"


def wrap_lines(
    text: str, lines: int, width: int, fm: QFontMetrics, wrap: bool = True
) -> tuple[list[str], bool]:
    """``text`` laid out in at most ``lines`` lines of ``width`` px, and whether some of it
    is left out: each "\\n" starts a line, words are wrapped at plain spaces when ``wrap``,
    and a line ends in "…" where text after it (or beyond ``width``) is left out."""
    out: list[str] = []
    for paragraph in text.split("\n"):
        line = ""
        for word in paragraph.split(" ") if wrap else [paragraph]:
            candidate = f"{line} {word}" if line else word
            if not line or fm.horizontalAdvance(candidate) <= width:
                line = candidate
            else:
                out.append(line)
                line = word
        out.append(line)
    elided = len(out) > lines
    if elided:
        # the rest on the last line shown, cut with "…" (it cannot fit: it wrapped)
        out = out[: lines - 1] + [" ".join(out[lines - 1 :]) + " …"]
    shown = [fm.elidedText(s, Qt.TextElideMode.ElideRight, max(width, 0)) for s in out]
    return shown, elided or shown != out


class ElidedLabel(QWidget):
    """Plain text in ``lines`` lines (wrapped at spaces when ``wrap``), elided with "…" where
    it does not fit; ``colour``: a CSS colour for the text (None: the palette's); ``small``: a
    smaller font; ``note``: room for one more line in a smaller gray font right under the text
    (:meth:`set_note`), so that a short text leaves its spare lines below both. While text is
    left out the tooltip shows all of it, unless a tooltip of its own was given with
    :meth:`set_tooltip`."""

    def __init__(
        self,
        text: str = "",
        *,
        lines: int = 1,
        wrap: bool = False,
        colour: str | None = None,
        small: bool = False,
        note: bool = False,
        parent: QWidget | None = None,
    ) -> None:
        super().__init__(parent)
        self._text = ""
        self._lines = max(1, int(lines))
        self._wrap = wrap
        self._colour = QColor(colour) if colour else None
        self._tooltip = ""
        self._shown: list[str] = []
        self._elided = False
        self._laid_width = -1
        self._has_note = note
        self._note = ""
        self._note_shown = ""
        self._note_font = self.font()
        self._note_font.setPointSizeF(self._note_font.pointSizeF() * SMALL)
        if small:
            self.setFont(self._note_font)
        # the layout decides the width; the height is always the same
        self.setSizePolicy(QSizePolicy.Policy.Ignored, QSizePolicy.Policy.Fixed)
        self.setText(text)

    def text(self) -> str:
        """The whole text (as set; non-breaking spaces are plain spaces here)."""
        return self._text.replace(NBSP, " ")

    def setText(self, text: str) -> None:  # noqa: N802 (Qt's spelling, as QLabel)
        """Show ``text``; a non-breaking space (:data:`NBSP`) keeps two words on one line."""
        if text == self._text:
            return
        self._text = text
        self._layout_text()
        self.update()

    def note(self) -> str:
        """The note under the text ("" if none)."""
        return self._note

    def set_note(self, note: str) -> None:
        """Show ``note`` (one line, elided) under the text; needs ``note=True``."""
        if not self._has_note:
            raise ParameterError(f"no room for the note {note!r}: make the ElidedLabel with note=True")
        if note != self._note:
            self._note = note
            self._layout_text()
            self.update()

    def set_tooltip(self, tip: str) -> None:
        """A tooltip of its own, shown always ("" : the whole text, while some is left out)."""
        self._tooltip = tip
        self._layout_text()

    def shown_lines(self) -> list[str]:
        """The lines as painted at the current width (plain spaces), the note's last."""
        self._fresh()
        return [s.replace(NBSP, " ") for s in self._shown] + ([self._note_shown] if self._note_shown else [])

    def is_elided(self) -> bool:
        """True when some of the text is left out at the current width."""
        self._fresh()
        return self._elided

    def sizeHint(self) -> QSize:  # noqa: N802
        """As wide as the text's longest line, ``lines`` lines (and the note's) high."""
        fm = self.fontMetrics()
        widest = max((fm.horizontalAdvance(p) for p in self._text.split("\n")), default=0)
        return QSize(widest, self._height())

    def minimumSizeHint(self) -> QSize:  # noqa: N802
        """A few characters wide, ``lines`` lines (and the note's) high."""
        return QSize(self.fontMetrics().horizontalAdvance("M…"), self._height())

    def _height(self) -> int:
        note = QFontMetrics(self._note_font).lineSpacing() if self._has_note else 0
        return self._lines * self.fontMetrics().lineSpacing() + note

    def resizeEvent(self, event: QResizeEvent) -> None:  # noqa: N802
        """Lay the text out again for the new width."""
        super().resizeEvent(event)
        self._layout_text()

    def paintEvent(self, event: QPaintEvent) -> None:  # noqa: N802
        """Draw the lines laid out for the current width."""
        self._fresh()
        painter = QPainter(self)
        if self._colour is not None:
            painter.setPen(self._colour)
        fm = self.fontMetrics()
        for i, line in enumerate(self._shown):
            painter.drawText(0, i * fm.lineSpacing() + fm.ascent(), line)
        if self._note_shown:
            painter.setFont(self._note_font)
            painter.setPen(QColor(NOTE_COLOUR))
            top = len(self._shown) * fm.lineSpacing()
            painter.drawText(0, top + QFontMetrics(self._note_font).ascent(), self._note_shown)
        painter.end()

    def _fresh(self) -> None:
        # a hidden widget is resized without a resize event: lay out for the width it has now
        if self._laid_width != self.width():
            self._layout_text()

    def _layout_text(self) -> None:
        self._laid_width = self.width()
        self._shown, self._elided = wrap_lines(self._text, self._lines, self.width(), self.fontMetrics(), self._wrap)
        if self._note:
            self._note_shown = QFontMetrics(self._note_font).elidedText(
                self._note, Qt.TextElideMode.ElideRight, max(self.width(), 0)
            )
            self._elided = self._elided or self._note_shown != self._note
        else:
            self._note_shown = ""
        whole = self.text() + (f"\n{self._note}" if self._note else "")
        self.setToolTip(self._tooltip or (whole if self._elided else ""))
