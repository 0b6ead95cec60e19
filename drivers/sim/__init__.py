"""The simulated world: the person, the scenarios, and what the sim drivers share."""
