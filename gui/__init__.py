"""The lab GUI (PySide6 + pyqtgraph, the ``gui`` extra): a client of the same engine that
``angvel measure`` and ``angvel daemon`` run (:mod:`angvel.instrument.acquire`), plus the DMD
validation-run wizard (:mod:`angvel.instrument.validate`). Nothing here adds science.

Importing :mod:`gui` or :mod:`angvel.gui.commands` does not import Qt; the windows live in modules
that do (:mod:`angvel.gui.app` and below).
"""
