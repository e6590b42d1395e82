"""Software-in-the-loop co-simulation toolkit for multirotor drones."""
