"""Experiments over seeds: learners side by side (``compare``, with the Ray backend), the factor
study (``factors``), the paper's report (``paper``), the generality experiment (``generality``) and
the state mappers' comparison (``mappers``)."""
