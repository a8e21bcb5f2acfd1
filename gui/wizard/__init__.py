"""The DMD validation-run wizard (paper Sec. 3) and its screenshots.

``ValidationWizard(parent, rig=None)`` opens the wizard (importing this package imports Qt);
``save_wizard_screenshots(directory, seed=0)`` saves one PNG per page (``angvel gui
--wizard-screenshots DIR``).
"""

from angvel.gui.wizard.screenshots import save_wizard_screenshots
from angvel.gui.wizard.wizard import ValidationWizard

__all__ = ["ValidationWizard", "save_wizard_screenshots"]
