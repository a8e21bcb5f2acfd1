"""The physics simulator of the sensor (paper Sec. 2): beams, particle blur, trajectories,
detector, scenes and particle flows. Import from the submodules, e.g.
``from angvel.instrument.sim.simulator import Simulator``."""
