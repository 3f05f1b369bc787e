"""Worlds tooling: the proof that a world can be done (``feasibility``) and the generated held-out
rooms (``worldgen``)."""
