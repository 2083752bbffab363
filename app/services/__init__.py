"""The study site's logic; routes call these with an open database session."""
