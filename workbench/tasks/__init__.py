"""Task-frame builders and demonstration sets: the simulated dust-sweeping task (``dust``)."""
