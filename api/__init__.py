"""FastAPI app of objectworld: routers, auth dependencies, error handlers."""
