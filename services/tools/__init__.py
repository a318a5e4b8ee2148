"""The offline commands: model tools, charts and ARL, the study, signatures and baselines."""
