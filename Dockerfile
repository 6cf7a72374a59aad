# The dispatch service: uvicorn on 0.0.0.0:8000, SQLite database on the /data volume.
#   docker build -t agv-dispatch .
#   docker run -p 8000:8000 -v dispatch-data:/data -e DISPATCH_API_KEY=change-me agv-dispatch
FROM python:3.11-slim

# DISPATCH_MODEL_PATH names the copied models/ folder whichever copy of the package is imported (/app/app, or the
# one pip installs into site-packages, which has no models/ beside it).
ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    DISPATCH_DATABASE_URL=sqlite:////data/dispatch.db \
    DISPATCH_MODEL_PATH=/app/models \
    DISPATCH_LOG_LEVEL=info

WORKDIR /app

# CPU-only torch first (the default index would pull a multi-GB CUDA build), then the project.
RUN pip install torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu
COPY pyproject.toml README.md alembic.ini ./
COPY app ./app
COPY sim_client ./sim_client
COPY migrations ./migrations
COPY models ./models
RUN pip install . \
    && useradd --create-home --uid 10001 dispatch \
    && mkdir -p /data \
    && chown dispatch:dispatch /data

USER dispatch
VOLUME ["/data"]
EXPOSE 8000

# Liveness from inside the container (no curl in the slim image): /healthz needs no key.
HEALTHCHECK --interval=30s --timeout=5s --start-period=20s --retries=3 \
    CMD ["python", "-c", "import urllib.request,sys; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=4).status == 200 else 1)"]

# Migrations are applied at start-up (lifespan); one worker process per SQLite database.
CMD ["uvicorn", "app.main:app", "--host", "0.0.0.0", "--port", "8000", "--workers", "1", "--proxy-headers"]
