"""Tests of the study site (``app/``) and its support: the test study, a scripted participant, the live server."""
