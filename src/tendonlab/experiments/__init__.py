"""The thesis experiments, each usable alone and as a step of ``tendonlab reproduce``."""
