"""One training loop for every learner: data sources, episode statistics, validation and checkpoints."""
