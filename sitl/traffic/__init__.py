"""Aircraft flown inside the simulator: rule-based pattern pilots, the
controllers that put in-process pilots on a world's aircraft, and scenes of
continuous pattern traffic."""
