"""The study site (FastAPI) and the ``leaderid`` command line."""
