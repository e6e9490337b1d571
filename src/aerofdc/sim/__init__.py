"""JSBSim flights: the simulation, its pilots and the patched JSBSim models."""
