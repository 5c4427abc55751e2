"""The ``yamabico`` command: one sub-command per job, the programs they share."""
