"""The FastAPI application: participant pages, the participant JSON API, media, researcher pages."""
