"""DMD validation runs (paper Sec. 3): comparing measured bursts with simulated ones."""
