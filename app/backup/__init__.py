"""``leaderid backup`` and ``leaderid restore``: one archive of a running site (database snapshot,
secrets, study files, stimulus sets) and its restoration into an empty data folder and database."""
