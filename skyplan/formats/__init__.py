"""Readers and writers of every workspace artifact, in matched pairs (``write_X`` / ``read_X``)."""
