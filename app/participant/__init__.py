"""The participant's side of the study site: the entry link, assignment to a condition, the
pages and JSON API of a session, trials and their scoring, and the stimulus media."""
