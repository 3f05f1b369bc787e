"""What the robot senses and the state it learns on: the SOM state mapper (``som``), the sonar
datasets it is trained on (``datasets``: collected in a world, or read from files), and ``build``, the
one module that puts the env, the state mapper and advice together (:func:`make_env`)."""
