"""A study as the site knows it: its definition file, its secret seed, its stimulus set, the
trained artifacts it uses, and its rows in the database."""
