"""Entry points: the command line, the reproduction plan and what the notebooks call."""
