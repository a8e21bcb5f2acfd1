"""Beam-design studies: which probe measures Ω best (issue 14; paper Sec. 7)."""
