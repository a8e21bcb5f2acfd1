"""The live path (DESIGN.md, "Data flow, live"): ring buffer, processing worker, results bus,
HDF5 recording, rig configuration, and the ``measure`` and ``daemon`` commands.

- :mod:`~instrument.acquire.ring` — preallocated sample ring, 64-bit index, per-consumer
  cursors, explicit overruns;
- :mod:`~instrument.acquire.source` — the DAQ thread feeding the ring;
- :mod:`~instrument.acquire.worker` — streaming detector thread, fit process pool, batched
  regressor, in-order publication, overload → ``skipped: overload``;
- :mod:`~instrument.acquire.bus` — bounded per-subscriber queues with explicit full policies;
- :mod:`~instrument.acquire.recorder` (the recording thread), :mod:`~instrument.acquire.runfile`
  (one SWMR HDF5 file, crash- and disk-full-safe), :mod:`~instrument.acquire.h5layout` (its
  layout), :mod:`~instrument.acquire.recording` (the reader and offline re-analysis);
- :mod:`~instrument.acquire.rig` — the validated TOML rig configuration;
- :mod:`~instrument.acquire.session` — one run, parts started and stopped in order;
- :mod:`~instrument.acquire.measure`, :mod:`~instrument.acquire.daemon`,
  :mod:`~instrument.acquire.commands` — the ``angvel measure`` and ``angvel daemon`` commands.
"""
