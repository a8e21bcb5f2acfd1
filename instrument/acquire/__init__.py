"""The live path (DESIGN.md, "Data flow, live"): ring buffer, processing worker, results bus,
HDF5 recording, rig configuration, and the ``measure`` and ``daemon`` commands.

- :mod:`~angvel.instrument.acquire.ring` — preallocated sample ring, 64-bit index, per-consumer
  cursors, explicit overruns;
- :mod:`~angvel.instrument.acquire.source` — the DAQ thread feeding the ring;
- :mod:`~angvel.instrument.acquire.worker` — streaming detector thread, fit process pool, batched
  regressor, in-order publication, overload → ``skipped: overload``;
- :mod:`~angvel.instrument.acquire.bus` — bounded per-subscriber queues with explicit full policies;
- :mod:`~angvel.instrument.acquire.recorder` (the recording thread), :mod:`~angvel.instrument.acquire.runfile`
  (one SWMR HDF5 file, crash- and disk-full-safe), :mod:`~angvel.instrument.acquire.h5layout` (its
  layout), :mod:`~angvel.instrument.acquire.recording` (the reader and offline re-analysis);
- :mod:`~angvel.instrument.acquire.rig` — the validated TOML rig configuration;
- :mod:`~angvel.instrument.acquire.session` — one run, parts started and stopped in order;
- :mod:`~angvel.instrument.acquire.measure`, :mod:`~angvel.instrument.acquire.daemon`,
  :mod:`~angvel.instrument.acquire.commands` — the ``angvel measure`` and ``angvel daemon`` commands.
"""
