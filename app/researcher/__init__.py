"""The researcher's side of the study site: exports, their statistics and figures, and the pages.

It also holds the live monitor with power planning, human vs AI, the study bundle and MTurk.
"""
