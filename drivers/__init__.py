"""Hardware drivers: one abstract base per device kind, real drivers and simulated devices."""
