"""Training portal (FastAPI): accounts, authentication, roles, sessions and their routers."""
