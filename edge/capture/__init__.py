"""Recording passes: the recording loop, and the ``edge record`` capture daemon around it."""
