"""Small files shipped with torch_garl: the shipped SOMs (:data:`SHIPPED_SOMS`). No torch here: the
command line's help names them without loading it."""

SHIPPED_SOMS = {"default": "default_som.pt", "general": "general_som.pt"}
"""The state mappers shipped with torch_garl, by name (``som: NAME`` in a config): ``default``, the
paper's 220 states (protocol §2); ``general``, ``configs/mappers/general.yaml`` (the nearest echo on
the right and the distance ahead, one map of 220 states; protocol §2, "A mapper that can express wall
following anywhere"). Both are trained on the same 20,000 readings of the training world and rebuilt
exactly by ``torch-garl som build-default [--name general] [--out FILE]``."""
