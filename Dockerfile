# CanonNav Edge planning service: the lean runtime + the server extra (FastAPI, uvicorn), no torch.
#   docker build -t canonnav-edge .
#   docker run --rm -p 8000:8000 -e CANONNAV_API_TOKEN="$(openssl rand -hex 32)" canonnav-edge
#   (it binds 0.0.0.0: without a token it refuses to start, unless -e CANONNAV_ALLOW_NO_TOKEN=true)
# Jetson: see docs/server.md (an L4T base image with onnxruntime-gpu and the CUDA/TensorRT providers).
# /docs and /redoc serve their assets from the server extra (fastapi-offline): no CDN, they work offline.

# ---- build: a virtual environment with the package and the server extra only ----
FROM python:3.11-slim-bookworm AS build
ENV PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PYTHONDONTWRITEBYTECODE=1
WORKDIR /src
# The whole context minus .dockerignore: every package pyproject.toml lists must exist to build the wheel
# (export/ and training/ included; their torch-side dependencies are extras that are not installed here).
COPY . .
RUN python -m venv /opt/venv \
    && /opt/venv/bin/pip install --no-cache-dir ".[server]" \
    && /opt/venv/bin/python -c "import canonnav.server.app, canonnav.runtime, sys; assert 'torch' not in sys.modules" \
    && /opt/venv/bin/canonnav serve --help > /dev/null

# ---- runtime: the venv, the default model, a non-root user ----
FROM python:3.11-slim-bookworm
ENV PATH=/opt/venv/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    CANONNAV_HOST=0.0.0.0 \
    CANONNAV_PORT=8000 \
    CANONNAV_MODEL_DIR=/opt/canonnav/models/default
RUN useradd --system --uid 10001 --no-create-home --shell /usr/sbin/nologin canonnav
COPY --from=build /opt/venv /opt/venv
COPY --chown=root:root models/default /opt/canonnav/models/default
USER 10001
WORKDIR /opt/canonnav
EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=5s --start-period=30s --retries=3 \
    CMD ["python", "-c", "import os, sys, urllib.request; port = os.environ.get('CANONNAV_PORT', '8000'); sys.exit(0 if urllib.request.urlopen(f'http://127.0.0.1:{port}/healthz', timeout=4).status == 200 else 1)"]
CMD ["canonnav", "serve"]
