"""The FastAPI application that serves both sides: ``create_app()``, the site's shared state,
error responses and the limits that keep a bot from hurting a running study."""
