"""CanonNav HTTP planning service (FastAPI + uvicorn) on the lean runtime; no torch."""
