"""Runs of many stages: ``leaderid train all`` (one resumable run folder), its evaluation, sweeps
through Ray, and ``leaderid bundle`` (a finished run becomes ``training/bundled/``)."""
