"""Hologram and pattern design: what the SLM and the DMD are asked to show, computed without
any device (paper Sec. 3.1; SLM facts Sec. 1–3).

Modules, one job each:

- :mod:`~angvel.instrument.optics.slm_models` — SLM panel specifications (SDE1024, …) and
  :func:`~angvel.instrument.optics.slm_models.slm_model`.
- :mod:`~angvel.instrument.optics.lut` — gray level ↔ phase calibration (``PhaseLUT``).
- :mod:`~angvel.instrument.optics.fields` — LG modes, the ±l petal target, the input beam, overlaps.
- :mod:`~angvel.instrument.optics.encoding` — Arrizón-type phase encodings of a complex field.
- :mod:`~angvel.instrument.optics.carrier` — the blazed carrier grating.
- :mod:`~angvel.instrument.optics.hologram` — target → hologram gray levels, with input checks.
- :mod:`~angvel.instrument.optics.relay` — SLM → Fourier plane → iris → 4f image at the DMD.
- :mod:`~angvel.instrument.optics.probe_holograms` — the hologram and efficiency of each
  candidate probe beam of a beam-design study (paper Sec. 6.3).
- :mod:`~angvel.instrument.optics.hologram_png` — 8-bit grayscale PNG writer/reader.
- :mod:`~angvel.instrument.optics.commands` — ``hologram_command`` for ``angvel hologram``.
- :mod:`~angvel.instrument.optics.dmd_geometry` — where the beam frame lies on the DLP4500's
  diamond mirror array.
- :mod:`~angvel.instrument.optics.dmd_render` — a particle transit rendered as binary DMD frames.
- :mod:`~angvel.instrument.optics.errors` — the errors of all of the above.

Importing this package imports none of its modules (each is imported where it is used), and
nothing here imports a device driver. See ``docs/slm.md`` and ``docs/dmd.md``.
"""
