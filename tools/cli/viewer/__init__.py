"""The page of ``yamabico view``: its static files (package data) and its local server."""
