"""The researcher's side of the study site: exports and their statistics and figures, the live
monitor with power planning, human vs AI, the study bundle, MTurk, and the researcher's pages."""
