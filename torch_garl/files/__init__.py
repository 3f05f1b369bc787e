"""What a run writes and reads on disk: run directories (``runs``), checkpoints (``checkpoint``),
policy files (``policy_file``), trajectories (``trajectory``) and the export of a run's policy
(``export``: :func:`load_policy`)."""
