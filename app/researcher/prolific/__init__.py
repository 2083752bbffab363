"""Prolific's researcher API (v1) from leaderid: the client (``api``), the study draft and its
transitions (``study``), the reconciliation of submissions with the site (``reconcile``), the
bonus ledger shared with MTurk (``app.researcher.ledger``) and Prolific's bonus batches
(``bonus``), and the ``leaderid prolific …`` commands (``commands``)."""
